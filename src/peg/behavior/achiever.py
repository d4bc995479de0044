"""The achiever: a goal-conditioned actor-critic rewarded by a learned temporal distance."""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn

from peg.behavior.actor_critic import ActorCritic, Imagined, frozen
from peg.config import BehaviorConfig
from peg.models.nets import mlp
from peg.models.rssm import State
from peg.models.world_model import WorldModel
from peg.optim import adam, optimizer_step


class Pairs(NamedTuple):
    """Index pairs into imagined rollouts (time, rollout) and their distance labels."""

    cur_t: torch.Tensor
    cur_b: torch.Tensor
    goal_t: torch.Tensor
    goal_b: torch.Tensor
    labels: torch.Tensor

    def to(self, device: torch.device) -> Pairs:
        return Pairs(*(x.to(device) for x in self))


class TemporalDistance(nn.Module):
    """D(x, g): predicted steps from embedding x to goal embedding g, divided by the horizon."""

    def __init__(self, embed_dim: int, cfg: BehaviorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.net = mlp(2 * embed_dim, 1, cfg.units, cfg.layers)
        self.opt = adam(self.net.parameters(), cfg.td_lr, 1e-5, cfg.weight_decay)

    def forward(self, x: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([x, goal], -1)).float().squeeze(-1)

    def steps(self, x: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """The distance in environment steps."""
        return self(x, goal) * self.cfg.horizon

    def pairs(
        self, length: int, sequence: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[Pairs, Pairs | None]:
        """Training pairs over imagined rollouts of `length` states; `sequence` (N,), a host
        tensor, names the replay sequence each rollout started from. The pairs are drawn on the
        host and copied to D's device, which never waits for the device.

        Positives: (i, b) -> (j, b), drawn uniformly from the pairs i <= j of one rollout
        among its first `length - 1` states (as the original's index grid over `imag_horizon`
        steps of its `imag_horizon + 1` states: the last state is never a positive), labelled
        (j - i) / horizon. Negatives: any states of rollouts started from different replay
        sequences, labelled length / horizon; None when the factor is 0 or all rollouts share
        one sequence.
        """
        cfg = self.cfg
        dev = self.net[0].weight.device
        rollouts = sequence.shape[0]
        grid = torch.triu_indices(length - 1, length - 1)  # every (i, j) with i <= j
        pick = torch.randint(0, grid.shape[1], (cfg.td_positives,), generator=generator)
        i, j = grid[0, pick], grid[1, pick]
        b = torch.randint(0, rollouts, (cfg.td_positives,), generator=generator)
        positives = Pairs(i, b, j, b, (j - i).float() / cfg.horizon).to(dev)

        n_neg = int(cfg.td_negative_factor * cfg.td_positives)
        order = torch.argsort(sequence, stable=True)
        ids, counts = torch.unique_consecutive(sequence[order], return_counts=True)
        if n_neg == 0 or len(ids) < 2:
            return positives, None
        # The r-th rollout outside b1's sequence: rollouts sorted by sequence, b1's block skipped.
        b1 = torch.randint(0, rollouts, (n_neg,), generator=generator)
        block_start = torch.cumsum(counts, 0) - counts
        block = torch.searchsorted(ids, sequence[b1])
        others = rollouts - counts[block]
        r = (torch.rand(n_neg, generator=generator) * others).long()
        r = torch.where(r < block_start[block], r, r + counts[block])
        b2 = order[r]
        labels = torch.full((n_neg,), length / cfg.horizon)
        t1 = torch.randint(0, length, (n_neg,), generator=generator)
        t2 = torch.randint(0, length, (n_neg,), generator=generator)
        return positives, Pairs(t1, b1, t2, b2, labels).to(dev)

    def update(self, embeds: torch.Tensor, sequence: torch.Tensor) -> dict[str, torch.Tensor]:
        """Regression step on embed-head outputs of imagined rollouts, shape (length, N, E),
        started from the replay sequences `sequence` (N,). Positives and negatives are averaged
        separately and added, as in the original."""
        embeds = embeds.detach()
        loss = torch.zeros((), device=embeds.device)
        for pairs in self.pairs(embeds.shape[0], sequence):
            if pairs is not None:
                pred = self(embeds[pairs.cur_t, pairs.cur_b], embeds[pairs.goal_t, pairs.goal_b])
                loss = loss + (pred - pairs.labels).pow(2).mean()
        applied = optimizer_step(loss, self.opt, self.net.parameters(), self.cfg.grad_clip)
        return {"td/loss": loss.detach(), "td/skipped": (~applied).float()}


class Achiever(nn.Module):
    """pi^G(a | s, g) with reward -D(embed_head(feat), enc(goal))."""

    def __init__(self, wm: WorldModel, action_dim: int, cfg: BehaviorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.ac = ActorCritic(wm.feat_size, wm.embed_dim, action_dim, cfg)
        self.distance = TemporalDistance(wm.embed_dim, cfg)

    def reward(self, wm: WorldModel, feat: torch.Tensor, goal_embed: torch.Tensor) -> torch.Tensor:
        """Rewards (H, N) of states 0..H-1 of features `feat` (H+1, N, F), each state's own
        (`ActorCritic.actor_objective`): minus the temporal distance to the goal."""
        feats = feat[:-1]
        goal = goal_embed.unsqueeze(0).expand(feats.shape[0], -1, -1)
        return -self.distance(wm.embed_head(feats), goal)

    def objective(self, wm: WorldModel, start: State, goal_embed: torch.Tensor) -> Imagined:
        """The imagined rollout toward `goal_embed`, its rewards and the actor's loss (one graph
        under `--compile`); call it with the world model and D frozen."""
        states, _, entropy = self.ac.imagine(wm.rssm, start, goal_embed, self.cfg.horizon)
        feat = states.feat()
        return self.ac.actor_objective(
            states, entropy, lambda: self.reward(wm, feat, goal_embed), goal_embed, feat
        )

    def train_step(
        self, wm: WorldModel, start: State, goal_embed: torch.Tensor, sequence: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """One actor-critic step toward `goal_embed` (N, E) from `start` (N,) and one step of D;
        `sequence` (N,) names the replay sequence of each start (D's negatives)."""
        goal_embed = goal_embed.detach()
        with frozen(wm, self.distance):
            imagined = self.objective(wm, start, goal_embed)
        metrics = {f"achiever/{k}": v for k, v in self.ac.update(imagined, goal_embed).items()}
        with torch.no_grad():
            embeds = wm.embed_head(imagined.states.feat().detach())
        metrics.update(self.distance.update(embeds, sequence))
        return metrics

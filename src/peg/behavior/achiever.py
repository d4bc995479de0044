"""The achiever: a goal-conditioned actor-critic rewarded by a learned temporal distance."""

from __future__ import annotations

import torch
from torch import nn

from peg.behavior.actor_critic import ActorCritic, frozen, optimizer_step
from peg.config import BehaviorConfig
from peg.models.nets import mlp
from peg.models.rssm import State
from peg.models.world_model import WorldModel


class TemporalDistance(nn.Module):
    """D(x, g): predicted steps from embedding x to goal embedding g, divided by the horizon."""

    def __init__(self, embed_dim: int, cfg: BehaviorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.net = mlp(2 * embed_dim, 1, cfg.units, cfg.layers)
        self.opt = torch.optim.Adam(self.net.parameters(), cfg.td_lr, eps=1e-5)

    def forward(self, x: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([x, goal], -1)).float().squeeze(-1)

    def steps(self, x: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """The distance in environment steps."""
        return self(x, goal) * self.cfg.horizon

    def pairs(
        self, length: int, rollouts: int, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Training pairs over `rollouts` imagined rollouts of `length` states.

        Positives: (i, b) -> (j, b) with i <= j, labelled (j - i) / horizon. Negatives: states
        of different rollouts, labelled length / horizon.
        Returns (cur_t, cur_b, goal_t, goal_b, labels).
        """
        cfg = self.cfg
        dev = self.net[0].weight.device
        n_pos = cfg.td_positives
        i = torch.randint(0, length, (n_pos,), generator=generator)
        j = torch.randint(0, length, (n_pos,), generator=generator)
        i, j = torch.minimum(i, j), torch.maximum(i, j)
        b = torch.randint(0, rollouts, (n_pos,), generator=generator)
        labels = (j - i).float() / cfg.horizon
        cur_t, cur_b, goal_t, goal_b = [i], [b], [j], [b]
        n_neg = int(cfg.td_negative_factor * n_pos)
        if n_neg > 0 and rollouts > 1:
            b1 = torch.randint(0, rollouts, (n_neg,), generator=generator)
            b2 = (b1 + torch.randint(1, rollouts, (n_neg,), generator=generator)) % rollouts
            cur_t.append(torch.randint(0, length, (n_neg,), generator=generator))
            goal_t.append(torch.randint(0, length, (n_neg,), generator=generator))
            cur_b.append(b1)
            goal_b.append(b2)
            labels = torch.cat([labels, torch.full((n_neg,), length / cfg.horizon)])
        indices = (torch.cat(x).to(dev) for x in (cur_t, cur_b, goal_t, goal_b))
        return (*indices, labels.to(dev))

    def update(self, embeds: torch.Tensor) -> dict[str, torch.Tensor]:
        """Regression step on embed-head outputs of imagined rollouts, shape (length, N, E)."""
        embeds = embeds.detach()
        cur_t, cur_b, goal_t, goal_b, labels = self.pairs(embeds.shape[0], embeds.shape[1])
        pred = self(embeds[cur_t, cur_b], embeds[goal_t, goal_b])
        loss = (pred - labels).pow(2).mean()
        applied = optimizer_step(loss, self.opt, self.net.parameters(), self.cfg.grad_clip)
        return {"td/loss": loss.detach(), "td/skipped": float(not applied)}


class Achiever(nn.Module):
    """pi^G(a | s, g) with reward -D(embed_head(feat), enc(goal))."""

    def __init__(self, wm: WorldModel, action_dim: int, cfg: BehaviorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.ac = ActorCritic(wm.feat_size, wm.embed_dim, action_dim, cfg)
        self.distance = TemporalDistance(wm.embed_dim, cfg)

    def reward(self, wm: WorldModel, states: State, goal_embed: torch.Tensor) -> torch.Tensor:
        """Rewards (H, N) for reaching states 1..H: minus the temporal distance to the goal."""
        feats = states.feat()[1:]
        goal = goal_embed.unsqueeze(0).expand(feats.shape[0], -1, -1)
        return -self.distance(wm.embed_head(feats), goal)

    def train_step(
        self, wm: WorldModel, start: State, goal_embed: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        goal_embed = goal_embed.detach()
        states, _, entropy = self.ac.imagine(wm.rssm, start, goal_embed, self.cfg.horizon)
        with frozen(wm, self.distance):
            rewards = self.reward(wm, states, goal_embed)
        metrics = {
            f"achiever/{k}": v
            for k, v in self.ac.update(states, entropy, rewards, goal_embed).items()
        }
        with torch.no_grad():
            embeds = wm.embed_head(states.feat().detach())
        metrics.update(self.distance.update(embeds))
        return metrics

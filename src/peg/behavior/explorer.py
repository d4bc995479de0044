"""The explorer: Plan2Explore's disagreement ensemble and an actor-critic maximising it."""

from __future__ import annotations

import torch
from torch import nn
from torch.utils.checkpoint import checkpoint

from peg.behavior.actor_critic import ActorCritic, Imagined, frozen, optimizer_step
from peg.config import BehaviorConfig
from peg.models.nets import EnsembleMLP
from peg.models.rssm import State
from peg.models.world_model import WorldModel


class Disagreement(nn.Module):
    """K heads predicting the next stochastic state from (features, action)."""

    def __init__(self, feat_size: int, action_dim: int, stoch: int, cfg: BehaviorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.heads = EnsembleMLP(cfg.ensemble, feat_size + action_dim, stoch, cfg.units, cfg.layers)
        self.opt = torch.optim.Adam(self.heads.parameters(), cfg.ensemble_lr, eps=1e-5)

    def reward(self, feat: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Intrinsic reward: mean over dimensions of the heads' standard deviation. Gradients
        are for `feat` and `action`: the heads learn in `update`, and the explorer calls this
        with them frozen.

        The (K, N, stoch) predictions are the largest tensors of an update (K x 15 x N imagined
        states), so they are made and reduced in chunks of rows and recomputed from the hidden
        activations in the backward pass (activation checkpointing) instead of being kept."""
        shape = feat.shape[:-1]
        x = torch.cat([feat, action], -1).reshape(-1, feat.shape[-1] + action.shape[-1])
        h = self.heads.hidden(x)
        # Detached: what the recomputation in backward saves must not depend on whether the
        # heads were frozen when the forward pass ran.
        w, b = self.heads.weights[-1].detach(), self.heads.biases[-1].detach()
        rows = max(1, self.CHUNK_ELEMENTS // (w.shape[0] * w.shape[-1]))
        if not torch.is_grad_enabled() or rows >= h.shape[1]:
            return _head_std(h, w, b).reshape(shape)
        chunks = [
            checkpoint(_head_std, h[:, i : i + rows], w, b, use_reentrant=False)
            for i in range(0, h.shape[1], rows)
        ]
        return torch.cat(chunks).reshape(shape)

    # Elements of one chunk's (K, rows, stoch) predictions: 4M (16 MiB in float32).
    CHUNK_ELEMENTS = 2**22

    def update(
        self, feat: torch.Tensor, action: torch.Tensor, next_stoch: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        x = torch.cat([feat, action], -1).reshape(-1, feat.shape[-1] + action.shape[-1]).detach()
        target = next_stoch.reshape(-1, next_stoch.shape[-1]).detach()
        preds = self.heads(x).float()
        loss = 0.5 * (preds - target.unsqueeze(0)).pow(2).sum(-1).mean(-1).sum()
        applied = optimizer_step(loss, self.opt, self.heads.parameters(), self.cfg.grad_clip)
        return {"ensemble/loss": loss.detach(), "ensemble/skipped": float(not applied)}


def _head_std(h: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Mean over output dimensions of the unbiased std over heads of h @ w + b, (K, N, .)."""
    preds = torch.baddbmm(b, h, w).float()
    # Written out: torch.std over dim 0 is ~100x slower on CPU.
    var = (preds - preds.mean(0)).pow(2).sum(0) / (preds.shape[0] - 1)
    return (var + 1e-8).sqrt().mean(-1)  # eps: finite gradient at var 0


class Explorer(nn.Module):
    """pi^E(a | s) rewarded by ensemble disagreement."""

    def __init__(self, wm: WorldModel, action_dim: int, cfg: BehaviorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.ac = ActorCritic(wm.feat_size, 0, action_dim, cfg)
        self.disagreement = Disagreement(wm.feat_size, action_dim, wm.cfg.stoch, cfg)

    def reward(self, states: State, actions: torch.Tensor) -> torch.Tensor:
        """Rewards (H, N) for transitions t -> t+1 of an imagined rollout."""
        return self.disagreement.reward(states.feat()[:-1], actions)

    def objective(self, wm: WorldModel, start: State) -> Imagined:
        """The imagined rollout from `start`, its rewards and the actor's loss (one graph under
        `--compile`); call it with the world model and the ensemble frozen."""
        states, actions, entropy = self.ac.imagine(wm.rssm, start, None, self.cfg.horizon)
        return self.ac.actor_objective(states, entropy, self.reward(states, actions), None)

    def train_step(self, wm: WorldModel, start: State) -> dict[str, torch.Tensor]:
        with frozen(wm, self.disagreement):
            imagined = self.objective(wm, start)
        return {f"explorer/{k}": v for k, v in self.ac.update(imagined, None).items()}

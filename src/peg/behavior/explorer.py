"""The explorer: Plan2Explore's disagreement ensemble and an actor-critic maximising it."""

from __future__ import annotations

import torch
from torch import nn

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
        with them frozen."""
        shape = feat.shape[:-1]
        x = torch.cat([feat, action], -1).reshape(-1, feat.shape[-1] + action.shape[-1])
        pre = self.heads.pre_activation(x)
        w, b = self.heads.weights[-1], self.heads.biases[-1]
        rows = max(1, self.CHUNK_ELEMENTS // (w.shape[0] * w.shape[-1]))
        return _HeadStd.apply(pre, w.detach(), b.detach(), rows).reshape(shape)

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


class _HeadStd(torch.autograd.Function):
    """r = mean_d std_k(p[k, :, d]) (unbiased) with p = ELU(pre) @ w + b, for pre (K, N, U).

    The (K, N, stoch) predictions are the largest tensors of an update (K heads on every
    imagined state), so they are made chunk by chunk of rows and never kept: while a chunk's
    predictions exist, the forward pass also computes dr[n]/dpre[:, n] (the same products the
    backward pass would need) and keeps only that, (K, N, U) like `pre` itself. The backward
    pass is then one multiplication. No gradient for w and b (the reward does not train them)."""

    @staticmethod
    def forward(ctx, pre: torch.Tensor, w: torch.Tensor, b: torch.Tensor, rows: int):
        heads, count, out_dim = pre.shape[0], pre.shape[1], w.shape[-1]
        rewards = torch.empty(
            count, device=pre.device, dtype=torch.promote_types(w.dtype, torch.float32)
        )
        jac = torch.empty_like(pre) if ctx.needs_input_grad[0] else None
        for i in range(0, count, rows):
            a = pre[:, i : i + rows]
            preds = torch.baddbmm(b, nn.functional.elu(a), w)
            preds = preds.to(torch.promote_types(preds.dtype, torch.float32))
            dev = preds - preds.mean(0)
            std = (dev.pow(2).sum(0) / (heads - 1) + 1e-8).sqrt()  # eps: finite at var 0
            rewards[i : i + rows] = std.mean(-1)
            if jac is not None:
                d_preds = dev / (std * ((heads - 1) * out_dim))
                d_h = torch.bmm(d_preds.to(w.dtype), w.transpose(1, 2))
                # Through the ELU: the kernel autograd itself uses for ELU's backward.
                torch.ops.aten.elu_backward(
                    d_h, 1.0, 1.0, 1.0, False, a, grad_input=jac[:, i : i + rows]
                )
        ctx.save_for_backward(jac)
        return rewards

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        (jac,) = ctx.saved_tensors
        return jac * grad.to(jac.dtype)[None, :, None], None, None, None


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

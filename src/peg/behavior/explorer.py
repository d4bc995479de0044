"""The explorer: Plan2Explore's disagreement ensemble and an actor-critic maximising it."""

from __future__ import annotations

import torch
from torch import nn

from peg.behavior.actor_critic import ActorCritic, Imagined, frozen
from peg.config import BehaviorConfig
from peg.models.nets import EnsembleMLP
from peg.models.rssm import State
from peg.models.world_model import WorldModel
from peg.optim import adam, optimizer_step


class Disagreement(nn.Module):
    """K heads predicting the next stochastic state from (features, action)."""

    def __init__(self, feat_size: int, action_dim: int, stoch: int, cfg: BehaviorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.heads = EnsembleMLP(cfg.ensemble, feat_size + action_dim, stoch, cfg.units, cfg.layers)
        self.opt = adam(self.heads.parameters(), cfg.ensemble_lr, eps=1e-5)

    def reward(self, *inputs: torch.Tensor) -> torch.Tensor:
        """Intrinsic reward of transitions given as the parts of (features, action), e.g.
        (feat, action) or (stoch, deter, action), concatenated along the last dimension: the
        mean over dimensions of the heads' standard deviation. Gradients are for the inputs:
        the heads learn in `update`, and the explorer calls this with them frozen."""
        shape = inputs[0].shape[:-1]
        parts = [part.reshape(shape.numel(), -1) for part in inputs]
        return _HeadStd.apply(self.heads, self.CHUNK_ELEMENTS, *parts).reshape(shape)

    # Elements of one chunk's activations, (K, rows, units) per layer and (K, rows, stoch)
    # predictions: 4M (16 MiB in float32).
    CHUNK_ELEMENTS = 2**22

    def update(
        self, feat: torch.Tensor, action: torch.Tensor, next_stoch: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        x = torch.cat([feat, action], -1).reshape(-1, feat.shape[-1] + action.shape[-1]).detach()
        target = next_stoch.reshape(-1, next_stoch.shape[-1]).detach()
        preds = self.heads(x).float()
        loss = 0.5 * (preds - target.unsqueeze(0)).pow(2).sum(-1).mean(-1).sum()
        applied = optimizer_step(loss, self.opt, self.heads.parameters(), self.cfg.grad_clip)
        return {"ensemble/loss": loss.detach(), "ensemble/skipped": (~applied).float()}


def _head_std(preds: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """mean_d std_k(preds[k, :, d]) (unbiased) for preds (K, rows, D), and its gradient."""
    heads, out_dim = preds.shape[0], preds.shape[-1]
    preds = preds.to(torch.promote_types(preds.dtype, torch.float32))
    dev = preds - preds.mean(0)
    std = (dev.pow(2).sum(0) / (heads - 1) + 1e-8).sqrt()  # eps: finite at var 0
    return std.mean(-1), dev / (std * ((heads - 1) * out_dim))


class _HeadStd(torch.autograd.Function):
    """The disagreement reward of x (N, inp), given as its parts (N, inp_i), under the ensemble,
    with its gradient for each part.

    The heads' activations on every imagined state are the largest tensors of an update (K x N
    x units per layer, K x N x stoch predictions), so they are made chunk by chunk of rows and
    never kept: while a chunk exists, the forward pass also computes dr[n]/dx[n] (the products
    the backward pass would need) and keeps only that, (N, inp) like x itself. The backward
    pass is then one multiplication. No gradient for the heads (the reward does not train
    them).

    Each part's gradient is a tensor of its own. Narrow views of one (N, inp) gradient would
    keep all of it alive for as long as any part's is: the actions' (N, A) until the backward
    pass reaches the rollout's first step."""

    @staticmethod
    def forward(ctx, heads: EnsembleMLP, chunk_elements: int, *parts: torch.Tensor):
        input_grad = any(ctx.needs_input_grad[2:])
        rewards, jac = heads.rows_with_input_grad(parts, chunk_elements, _head_std, input_grad)
        ctx.sizes = [part.shape[-1] for part in parts]
        ctx.save_for_backward(jac)
        return rewards

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        (jac,) = ctx.saved_tensors
        grad = grad.to(jac.dtype)[:, None]
        return None, None, *(part * grad for part in jac.split(ctx.sizes, -1))


class Explorer(nn.Module):
    """pi^E(a | s) rewarded by ensemble disagreement."""

    def __init__(self, wm: WorldModel, action_dim: int, cfg: BehaviorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.ac = ActorCritic(wm.feat_size, 0, action_dim, cfg)
        self.disagreement = Disagreement(wm.feat_size, action_dim, wm.cfg.stoch, cfg)

    def reward(self, states: State, actions: torch.Tensor) -> torch.Tensor:
        """Rewards (H, N) for transitions t -> t+1 of an imagined rollout."""
        # The parts, not feat()[:-1]: the backward pass then slices each part's gradient
        # instead of making a (H+1, N, feat) one.
        return self.disagreement.reward(states.stoch[:-1], states.deter[:-1], actions)

    def objective(self, wm: WorldModel, start: State) -> Imagined:
        """The imagined rollout from `start`, its rewards and the actor's loss (one graph under
        `--compile`); call it with the world model and the ensemble frozen."""
        states, actions, entropy = self.ac.imagine(wm.rssm, start, None, self.cfg.horizon)
        return self.ac.actor_objective(states, entropy, lambda: self.reward(states, actions), None)

    def train_step(self, wm: WorldModel, start: State) -> dict[str, torch.Tensor]:
        with frozen(wm, self.disagreement):
            imagined = self.objective(wm, start)
        return {f"explorer/{k}": v for k, v in self.ac.update(imagined, None).items()}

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
    """K heads predicting the next stochastic state stoch[t+1] from (feat[t], action[t]),
    where action[t] is the action that led *into* step t (the replay's convention, zeros at an
    episode start), as the original's Plan2Explore (`disag_action_cond`, `disag_offset` 1)."""

    def __init__(self, feat_size: int, action_dim: int, stoch: int, cfg: BehaviorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.heads = EnsembleMLP(cfg.ensemble, feat_size + action_dim, stoch, cfg.units, cfg.layers)
        self.opt = adam(self.heads.parameters(), cfg.ensemble_lr, 1e-5, cfg.weight_decay)

    def reward(self, *inputs: torch.Tensor) -> torch.Tensor:
        """Intrinsic reward at states given as the parts of (features, the action that led
        there), e.g. (feat, action) or (stoch, deter, action), concatenated along the last
        dimension: the mean over dimensions of the heads' standard deviation, in float32 under
        autocast. Gradients are for the inputs: the heads learn in `update`, and the explorer
        calls this with them frozen."""
        shape = inputs[0].shape[:-1]
        parts = [part.reshape(shape.numel(), -1) for part in inputs]
        return _HeadStd.apply(self.heads, self.CHUNK_ELEMENTS, *parts).reshape(shape)

    def rollout_reward(self, states: State, actions: torch.Tensor) -> torch.Tensor:
        """Rewards (H, N) of states 0..H-1 of an imagined rollout (states (H+1, N), actions
        (H, N, A), actions[t] taken at state t), each state's own (`ActorCritic.actor_objective`):
        the disagreement at (feat[t], the action that led into t), zeros into the start, as the
        original's reward of step t."""
        into = torch.cat([torch.zeros_like(actions[:1]), actions[:-1]], 0)
        # The parts, not feat()[:-1]: the backward pass then slices each part's gradient
        # instead of making a (H+1, N, feat) one.
        return self.reward(states.stoch[:-1], states.deter[:-1], into)

    # Elements of one chunk's activations, (K, rows, units) per layer and (K, rows, stoch)
    # predictions: 4M (16 MiB in float32).
    CHUNK_ELEMENTS = 2**22

    def update(self, post: State, action: torch.Tensor) -> dict[str, torch.Tensor]:
        """One step on replay sequences: posterior states `post` (B, T) and the replay's
        actions (B, T, A), action[:, t] the one that led into step t. The heads learn
        stoch[:, t+1] from (feat[:, t], action[:, t]); the loss is the sum over heads of the
        mean unit-variance Gaussian negative log-likelihood (up to a constant), in float32."""
        feat = post.feat()[:, :-1]
        x = torch.cat([feat, action[:, :-1].to(feat.dtype)], -1).flatten(0, 1).detach()
        target = post.stoch[:, 1:].flatten(0, 1).detach().float()
        preds = self.heads(x)
        loss = 0.5 * (preds - target.unsqueeze(0)).pow(2).sum(-1).mean(-1).sum()
        applied = optimizer_step(loss, self.opt, self.heads.parameters(), self.cfg.grad_clip)
        return {"ensemble/loss": loss.detach(), "ensemble/skipped": (~applied).float()}


def _head_std(preds: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """mean_d std_k(preds[k, :, d]) for preds (K, rows, D), and its gradient. The std over the
    heads is the population one (divided by K), the original's `tf.math.reduce_std`."""
    heads, out_dim = preds.shape[0], preds.shape[-1]
    preds = preds.to(torch.promote_types(preds.dtype, torch.float32))
    dev = preds - preds.mean(0)
    std = (dev.pow(2).mean(0) + 1e-8).sqrt()  # eps: finite at var 0
    return std.mean(-1), dev / (std * (heads * out_dim))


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
        """Rewards (H, N) of states 0..H-1 of an imagined rollout: `Disagreement.rollout_reward`
        of its ensemble."""
        return self.disagreement.rollout_reward(states, actions)

    def objective(self, wm: WorldModel, start: State) -> Imagined:
        """The imagined rollout from `start`, its rewards and the actor's loss (one graph under
        `--compile`); call it with the world model and the ensemble frozen."""
        states, actions, entropy = self.ac.imagine(wm.rssm, start, None, self.cfg.horizon)
        return self.ac.actor_objective(states, entropy, lambda: self.reward(states, actions), None)

    def train_step(self, wm: WorldModel, start: State) -> dict[str, torch.Tensor]:
        with frozen(wm, self.disagreement):
            imagined = self.objective(wm, start)
        return {f"explorer/{k}": v for k, v in self.ac.update(imagined, None).items()}

"""Actor-critic trained in imagination by backpropagating lambda-returns through the dynamics.

Shared by the achiever (conditioned on a goal embedding) and the explorer (no conditioning).
"""

from __future__ import annotations

import contextlib
import itertools
from collections.abc import Callable
from typing import NamedTuple

import torch
from torch import nn
from torch.nn import functional as F

from peg.config import BehaviorConfig
from peg.models.nets import TruncatedNormal, mlp, requires_grad_flags, sigmoid_std
from peg.models.rssm import RSSM, State
from peg.optim import adam, optimizer_step


def frozen(*modules: nn.Module) -> contextlib.AbstractContextManager[None]:
    """Stop gradients into the modules' parameters (they still pass gradients to their inputs)."""
    params = [p for m in modules for p in m.parameters()]
    return requires_grad_flags(params, [False] * len(params))


def lambda_returns(
    rewards: torch.Tensor, values: torch.Tensor, discount: float, lam: float
) -> torch.Tensor:
    """TD(lambda) targets, the original's `lambda_return(reward[:-1], value[:-1], disc[:-1],
    bootstrap=value[-1])`. rewards (H, N): state t's own reward, of states 0..H-1; values
    (H+1, N) of states 0..H (values[0] is not read). Returns (H, N) targets of states 0..H-1:
    R_t = r_t + discount * ((1 - lam) * v_{t+1} + lam * R_{t+1}), with R_H = v_H."""
    out = []
    last = values[-1]
    for t in reversed(range(rewards.shape[0])):
        last = rewards[t] + discount * ((1 - lam) * values[t + 1] + lam * last)
        out.append(last)
    return torch.stack(out[::-1], 0)


class Imagined(NamedTuple):
    """An imagined rollout scored for the actor: what `ActorCritic.update` steps on."""

    states: State  # (H+1, N): the start and the imagined states
    rewards: torch.Tensor  # (H, N) each state's own reward, states 0..H-1
    returns: torch.Tensor  # (H, N) lambda-returns of states 0..H-1: the critic's targets
    weights: torch.Tensor  # (H, 1) discount of reaching states 0..H-1
    entropy: torch.Tensor  # (H-1, N) the actor's entropy at states 0..H-2
    actor_loss: torch.Tensor


def _read_host_updates(module: ActorCritic, _incompatible_keys: object) -> None:
    module.host_updates = int(module.updates)


class ActorCritic(nn.Module):
    """Tanh-mean truncated-normal actor and a critic with a slow target copy."""

    def __init__(self, feat_size: int, cond_size: int, action_dim: int, cfg: BehaviorConfig):
        super().__init__()
        self.cfg = cfg
        inp = feat_size + cond_size
        self.actor = mlp(inp, 2 * action_dim, cfg.units, cfg.layers)
        self.critic = mlp(inp, 1, cfg.units, cfg.layers)
        # Initialised on its own, as the original's: the first update's targets read it, then
        # it is a copy of the critic (`update`).
        self.slow_critic = mlp(inp, 1, cfg.units, cfg.layers).requires_grad_(False)
        self.actor_opt = adam(self.actor.parameters(), cfg.actor_lr, 1e-5, cfg.weight_decay)
        self.critic_opt = adam(self.critic.parameters(), cfg.critic_lr, 1e-5, cfg.weight_decay)
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))  # kept in checkpoints
        # Its host copy decides when the slow critic is refreshed, without waiting on the device.
        self.host_updates = 0
        self.register_load_state_dict_post_hook(_read_host_updates)

    @staticmethod
    def _run(net: nn.Sequential, feat: torch.Tensor, cond: torch.Tensor | None) -> torch.Tensor:
        """`net` on the features with the condition appended; a (N, C) condition is broadcast
        over the time axis of (T, N, F) features. The first layer takes the two parts, so the
        (T, N, F + C) concatenation is never made (at sheeprl's XS sizes it was the largest
        tensor at the update's peak) and the condition's product is made once per row of it."""
        if cond is None:
            return net(feat)
        first = net[0]
        w_feat, w_cond = first.weight.split([feat.shape[-1], cond.shape[-1]], 1)
        x = F.linear(feat, w_feat, first.bias) + F.linear(cond, w_cond)
        for layer in itertools.islice(net, 1, None):
            x = layer(x)
        return x

    def dist(self, feat: torch.Tensor, cond: torch.Tensor | None = None) -> TruncatedNormal:
        mean, std = self._run(self.actor, feat, cond).float().chunk(2, -1)
        return TruncatedNormal(torch.tanh(mean), sigmoid_std(std))

    def act(self, feat: torch.Tensor, cond: torch.Tensor | None, sample: bool) -> torch.Tensor:
        d = self.dist(feat, cond)
        return d.rsample() if sample else d.mode()

    def value(self, feat: torch.Tensor, cond: torch.Tensor | None, slow: bool) -> torch.Tensor:
        net = self.slow_critic if slow else self.critic
        return self._run(net, feat, cond).float().squeeze(-1)

    def imagine(
        self, rssm: RSSM, start: State, cond: torch.Tensor | None, horizon: int
    ) -> tuple[State, torch.Tensor, torch.Tensor]:
        """Roll the actor forward in the dynamics; returns states (H+1, N), actions (H, N, A)
        and the actor's entropy at each step (H, N). Train with the dynamics `frozen`.

        The actor sees each state through a stop-gradient, as in Dreamer: the return's gradient
        reaches the actor through its actions and the dynamics, not through its own inputs."""
        entropies = []

        def policy(feat: torch.Tensor) -> torch.Tensor:
            d = self.dist(feat.detach(), cond)
            # With `recompute_rollouts` the backward pass runs this again; those appends go to
            # a list that is already stacked below and are never read.
            entropies.append(d.entropy().sum(-1))
            return d.rsample()

        states, actions = rssm.imagine(start, policy, horizon, self.cfg.recompute_rollouts)
        return states, actions, torch.stack(entropies, 0)

    def actor_objective(
        self,
        states: State,
        entropy: torch.Tensor,
        reward: Callable[[], torch.Tensor],
        cond: torch.Tensor | None,
        feat: torch.Tensor | None = None,
    ) -> Imagined:
        """The actor's loss on an imagined rollout of H steps (states (H+1, N), the actor's
        entropy (H, N) at states 0..H-1) whose rewards, `reward()` (H, N), are differentiable
        functions of the states (dynamics backprop), as the original's DreamerV2 actor-critic:

        - `reward()[t]` is state t's own reward, for states 0..H-1 (the last state's would only
          be bootstrapped over, so it is not computed);
        - the targets are the lambda-returns R_0..R_{H-1} (`lambda_returns`) from the slow
          critic's values of states 1..H;
        - the actor maximises R_1..R_{H-1} plus the entropy bonus at states 0..H-2, weighted by
          the discount of reaching states 0..H-2 (R_0 is not the actor's: the start state comes
          from the replay; the action at state H-1 is trained through the value of state H).

        A reward computed from `states.feat()` passes that tensor as `feat`, and the critic
        reads the same one. The rewards are computed after the values, so their backward pass
        runs first and leaves a fresh gradient for the states, into which the critic's is added
        in place. In the other order, or from two `feat` tensors, each sum is a new tensor of
        the states' size (64 MiB at sheeprl's XS sizes)."""
        cfg = self.cfg
        values = self.value(states.feat() if feat is None else feat, cond, slow=True)
        rewards = reward()
        returns = lambda_returns(rewards, values, cfg.discount, cfg.lam)
        steps = torch.arange(returns.shape[0], device=returns.device, dtype=returns.dtype)
        weights = (cfg.discount**steps).unsqueeze(1)  # discount of reaching each start state
        entropy = entropy[:-1]
        actor_loss = -(weights[:-1] * (returns[1:] + cfg.actor_entropy * entropy)).mean()
        return Imagined(states, rewards, returns, weights, entropy, actor_loss)

    def update(self, imagined: Imagined, cond: torch.Tensor | None) -> dict[str, torch.Tensor]:
        """One actor step on the rollout's loss and one critic step: v(s_t) toward R_t for
        states 0..H-1, weighted by the discount of reaching s_t; then, every
        `slow_target_every` updates from the first, the slow critic becomes a copy."""
        cfg = self.cfg
        actor_ok = optimizer_step(
            imagined.actor_loss, self.actor_opt, self.actor.parameters(), cfg.grad_clip
        )
        feats = imagined.states.feat()[:-1].detach()
        pred = self._run(self.critic, feats, cond).float().squeeze(-1)
        returns = imagined.returns.detach()
        critic_loss = 0.5 * (imagined.weights * (pred - returns).pow(2)).mean()
        critic_ok = optimizer_step(
            critic_loss, self.critic_opt, self.critic.parameters(), cfg.grad_clip
        )

        # As the original: copied when the count of earlier updates is a multiple of
        # `slow_target_every`, i.e. after updates 1, 101, 201, ...
        if self.host_updates % cfg.slow_target_every == 0:
            self.slow_critic.load_state_dict(self.critic.state_dict())
        self.host_updates += 1
        self.updates.fill_(self.host_updates)
        return {
            "actor_loss": imagined.actor_loss.detach(),
            "critic_loss": critic_loss.detach(),
            "return": returns.mean(),
            "reward": imagined.rewards.detach().mean(),
            "entropy": imagined.entropy.detach().mean(),
            "skipped": (~actor_ok).float() + (~critic_ok).float(),
        }

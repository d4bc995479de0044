"""Recurrent state-space model with a continuous Gaussian stochastic state."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import torch
from torch import nn
from torch.utils.checkpoint import checkpoint

from peg.models.nets import (
    Float32Linear,
    LayerNormGRUCell,
    glorot_,
    requires_grad_flags,
    sigmoid_std,
)


@dataclass
class State:
    """An RSSM state; every tensor has the same leading batch shape. `mean` and `std`, the
    distribution `stoch` was drawn from, are None in imagined rollouts (nothing reads them
    there, and stacked over the horizon they would be the rollout's largest tensors)."""

    stoch: torch.Tensor
    deter: torch.Tensor
    mean: torch.Tensor | None = None
    std: torch.Tensor | None = None

    def feat(self) -> torch.Tensor:
        return torch.cat([self.stoch, self.deter], -1)

    def detach(self) -> State:
        return self.map(torch.Tensor.detach)

    def map(self, fn) -> State:
        stats = (None if t is None else fn(t) for t in (self.mean, self.std))
        return State(fn(self.stoch), fn(self.deter), *stats)

    @staticmethod
    def stack(states: list[State], dim: int) -> State:
        """Stacked states; `mean` and `std` only where every state has them."""

        def field(name: str) -> torch.Tensor | None:
            parts = [getattr(s, name) for s in states]
            return None if any(p is None for p in parts) else torch.stack(parts, dim)

        return State(*(field(k) for k in ("stoch", "deter", "mean", "std")))


class RSSM(nn.Module):
    """h_t = GRU(h_{t-1}, [z_{t-1}, a_t]); prior p(z_t | h_t); posterior q(z_t | h_t, e_t)."""

    def __init__(self, action_dim: int, embed_dim: int, deter: int, stoch: int, hidden: int):
        super().__init__()
        self.deter_size, self.stoch_size = deter, stoch
        self.img_in = nn.Sequential(nn.Linear(stoch + action_dim, hidden), nn.ELU(inplace=True))
        self.cell = LayerNormGRUCell(hidden, deter)
        # The prior's and posterior's statistics (the KL loss, the states) in float32.
        self.prior_net = nn.Sequential(
            nn.Linear(deter, hidden), nn.ELU(inplace=True), Float32Linear(hidden, 2 * stoch)
        )
        self.post_net = nn.Sequential(
            nn.Linear(deter + embed_dim, hidden),
            nn.ELU(inplace=True),
            Float32Linear(hidden, 2 * stoch),
        )
        glorot_(self)

    @property
    def feat_size(self) -> int:
        return self.deter_size + self.stoch_size

    def initial(self, batch: int, device: torch.device) -> State:
        z = torch.zeros(batch, self.stoch_size, device=device)
        return State(z, torch.zeros(batch, self.deter_size, device=device), z, torch.ones_like(z))

    def _dist_state(self, stats: torch.Tensor, deter: torch.Tensor, sample: bool) -> State:
        mean, std = stats.float().chunk(2, -1)
        std = sigmoid_std(std)
        stoch = mean + std * torch.randn_like(mean) if sample else mean
        return State(stoch, deter, mean, std)

    def img_step(self, prev: State, action: torch.Tensor, sample: bool = True) -> State:
        """One prior step: the next state imagined from the previous state and an action."""
        x = self.img_in(torch.cat([prev.stoch, action], -1))
        deter = self.cell(x, prev.deter).float()
        return self._dist_state(self.prior_net(deter), deter, sample)

    def obs_step(
        self, prev: State, action: torch.Tensor, embed: torch.Tensor, sample: bool = True
    ) -> tuple[State, State]:
        """(posterior, prior) after taking `action` and observing `embed`."""
        prior = self.img_step(prev, action, sample)
        stats = self.post_net(torch.cat([prior.deter, embed], -1))
        return self._dist_state(stats, prior.deter, sample), prior

    def observe(
        self, embed: torch.Tensor, action: torch.Tensor, is_first: torch.Tensor, start: State
    ) -> tuple[State, State]:
        """Filter a (B, T) sequence. `is_first` resets the state to zeros at episode starts."""
        posts, priors = [], []
        state = start
        for t in range(embed.shape[1]):
            keep = (~is_first[:, t]).float().unsqueeze(-1)
            state = state.map(lambda x, k=keep: x * k)
            post, prior = self.obs_step(state, action[:, t] * keep, embed[:, t])
            posts.append(post)
            priors.append(prior)
            state = post
        return State.stack(posts, 1), State.stack(priors, 1)

    def imagine(
        self, start: State, policy, horizon: int, recompute: bool = False
    ) -> tuple[State, torch.Tensor]:
        """Roll `policy(feat) -> action` forward for `horizon` prior steps.

        Returns the states (horizon + 1, N, ...) including the start, without `mean` and
        `std`, and the actions (horizon, N, A) taken from states 0..horizon-1. With `recompute`
        (and gradients on), each step keeps only its input state for the backward pass and runs
        again there (activation checkpointing, same random draws): less memory, one more
        forward pass.
        """
        state = State(start.stoch, start.deter)
        states, actions = [state], []
        for _ in range(horizon):
            if recompute and torch.is_grad_enabled():
                # A compiled graph fixes the flags when it is traced; eager needs the contexts.
                contexts = {} if torch.compiler.is_compiling() else {"context_fn": self._contexts}
                stoch, deter, action = checkpoint(
                    self._policy_step,
                    policy,
                    state.stoch,
                    state.deter,
                    use_reentrant=False,
                    **contexts,
                )
            else:
                stoch, deter, action = self._policy_step(policy, state.stoch, state.deter)
            state = State(stoch, deter)
            states.append(state)
            actions.append(action)
        return State.stack(states, 0), torch.stack(actions, 0)

    def _contexts(self) -> tuple[contextlib.AbstractContextManager[None], ...]:
        """(forward, recompute) contexts for `checkpoint`: the recomputation sees this model's
        `requires_grad` flags as they were in the forward pass (e.g. `frozen` by the caller),
        whatever they are when the backward pass runs, so it saves the same tensors."""
        params = list(self.parameters())
        flags = [p.requires_grad for p in params]
        return contextlib.nullcontext(), requires_grad_flags(params, flags)

    def _policy_step(
        self, policy, stoch: torch.Tensor, deter: torch.Tensor
    ) -> tuple[torch.Tensor, ...]:
        """One imagined step as a function of tensors (what `checkpoint` recomputes)."""
        action = policy(torch.cat([stoch, deter], -1))
        state = self.img_step(State(stoch, deter), action)
        return state.stoch, state.deter, action


def kl_normal(mean_a, std_a, mean_b, std_b) -> torch.Tensor:
    """KL(N_a || N_b) summed over the last dimension."""
    var_ratio = (std_a / std_b) ** 2
    t1 = ((mean_a - mean_b) / std_b) ** 2
    return 0.5 * (var_ratio + t1 - 1.0 - torch.log(var_ratio)).sum(-1)

"""Helpers shared by pickers: goal candidates drawn from replay, and goal embeddings."""

from __future__ import annotations

import numpy as np
import torch

from peg.goals.base import PickContext


def replay_goals(ctx: PickContext, n: int) -> np.ndarray:
    """Goal-space vectors (m, G) of up to `n` replay states (the replay must not be empty).

    A replay holding at most `n` rows gives every row once; a larger one gives `n` uniform draws
    (with replacement) over all stored rows.
    """
    replay = ctx.replay
    if replay.num_steps + replay.num_episodes <= n:
        states = np.concatenate([ep["state"] for ep in replay.episodes()])
    else:
        states = replay.sample(n, 1, rng=ctx.rng)["state"][:, 0]
    return np.stack([ctx.env.state_to_goal(s) for s in states]).astype(np.float32)


def goal_embeddings(ctx: PickContext, goals: np.ndarray) -> torch.Tensor:
    """The agent's encoder embeddings (N, E) of goal-space vectors (N, G), via goal observations."""
    return ctx.agent.encode_goal(np.stack([ctx.env.goal_observation(g) for g in goals]))

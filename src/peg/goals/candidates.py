"""Helpers shared by pickers: goal candidates drawn from replay, and goal embeddings."""

from __future__ import annotations

import numpy as np
import torch

from peg.goals.base import PickContext


def replay_candidates(ctx: PickContext, n: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Goal-space vectors (m, G) of up to `n` replay steps and, for pixel environments, their
    stored frames (m, H, W, C) (None for state environments). The replay must not be empty.

    A replay holding at most `n` rows gives every row once; a larger one gives `n` uniform draws
    (with replacement) over all stored rows.
    """
    replay = ctx.replay
    keys = ["state"] + (["image"] if ctx.env.obs_key == "image" else [])
    if replay.num_steps + replay.num_episodes <= n:
        rows = {k: np.concatenate([ep[k] for ep in replay.episodes()]) for k in keys}
    else:
        sample = replay.sample(n, 1, rng=ctx.rng)
        rows = {k: sample[k][:, 0] for k in keys}
    goals = np.stack([ctx.env.state_to_goal(s) for s in rows["state"]]).astype(np.float32)
    return goals, rows.get("image")


def replay_goals(ctx: PickContext, n: int) -> np.ndarray:
    """Goal-space vectors (m, G) of up to `n` replay steps; see `replay_candidates`."""
    return replay_candidates(ctx, n)[0]


def goal_embeddings(
    ctx: PickContext, goals: np.ndarray, frames: np.ndarray | None = None
) -> torch.Tensor:
    """The agent's encoder embeddings (N, E) of goals: of their stored `frames` when given, else
    of the goal observations of the goal-space vectors (N, G)."""
    if frames is None:
        frames = np.stack([ctx.env.goal_observation(g) for g in goals])
    return ctx.agent.encode_goal(frames)

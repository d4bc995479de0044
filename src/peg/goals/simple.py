"""Simple pickers: uniform in the goal bounds, and a random state from replay (LEXA)."""

from __future__ import annotations

import numpy as np

from peg.goals.base import Goal, GoalPicker, PickContext
from peg.goals.candidates import replay_candidates


class RandomPicker(GoalPicker):
    """A uniformly random point of the goal space."""

    name = "random"

    def pick(self, ctx: PickContext) -> np.ndarray:
        return ctx.rng.uniform(self.low, self.high).astype(np.float32)


class ReplayPicker(GoalPicker):
    """A uniformly random replay step, as LEXA's training goals (with its stored frame in pixel
    environments)."""

    name = "replay"

    def pick(self, ctx: PickContext) -> np.ndarray | Goal:
        if ctx.replay.num_episodes == 0:
            return self.clip(ctx.env.state_to_goal(ctx.state))
        goals, frames = replay_candidates(ctx, 1)
        return self.replay_step_goal(goals, frames, 0)

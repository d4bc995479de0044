"""Simple pickers: uniform in the goal bounds, and a random state from replay (LEXA)."""

from __future__ import annotations

import numpy as np

from peg.goals.base import GoalPicker, PickContext


class RandomPicker(GoalPicker):
    """A uniformly random point of the goal space."""

    name = "random"

    def pick(self, ctx: PickContext) -> np.ndarray:
        return ctx.rng.uniform(self.low, self.high).astype(np.float32)


class ReplayPicker(GoalPicker):
    """The underlying state of a uniformly random replay step, as LEXA's training goals."""

    name = "replay"

    def pick(self, ctx: PickContext) -> np.ndarray:
        if ctx.replay.num_episodes == 0:
            return self.clip(ctx.state)
        sample = ctx.replay.sample(1, 1, rng=ctx.rng)
        return self.clip(ctx.env.state_to_goal(sample["state"][0, 0]))

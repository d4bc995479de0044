"""The goal-picker interface and the context a picker sees."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from peg.agent import Agent
    from peg.envs.base import GoalEnv
    from peg.models.rssm import State
    from peg.replay import Replay


@dataclass(frozen=True)
class Goal:
    """A picked goal: its goal-space vector and, when the picker chose a stored replay step of a
    pixel environment, that step's stored frame (used as the goal image instead of one rendered
    from the vector; Mario cannot render arbitrary states, and a rendered frame is an
    approximation elsewhere)."""

    vector: np.ndarray
    observation: np.ndarray | None = None


def as_goal(picked: np.ndarray | Goal) -> Goal:
    """A picker's result as a `Goal` (vector pickers return the bare vector)."""
    if isinstance(picked, Goal):
        return picked
    return Goal(np.asarray(picked, np.float32))


@dataclass
class PickContext:
    """Read access to what a picker may use when choosing the next episode's goal."""

    agent: Agent
    env: GoalEnv
    replay: Replay
    latent: State
    """Posterior latent (batch 1) after the episode's first observation."""
    state: np.ndarray
    """The underlying state at the start of the episode."""
    rng: np.random.Generator


class GoalPicker:
    """Chooses a goal-space vector for each training episode.

    Subclasses set ``name`` and implement `pick`, which returns the goal-space vector, or a `Goal`
    carrying the stored frame when the goal is a replay step; `observe` sees every finished
    training episode.
    Everything a picker remembers goes through `state_dict` so a resumed run picks the same goals.
    """

    name: str = ""

    def __init__(self, cfg: Any, env: GoalEnv) -> None:
        self.cfg = cfg
        self.low = np.asarray(env.goal_low, dtype=np.float32)
        self.high = np.asarray(env.goal_high, dtype=np.float32)

    def pick(self, ctx: PickContext) -> np.ndarray | Goal:
        raise NotImplementedError

    def observe(self, episode: dict[str, np.ndarray]) -> None:
        """Called with every finished training episode (the replay dict)."""

    def clip(self, goal: np.ndarray) -> np.ndarray:
        return np.clip(goal, self.low, self.high).astype(np.float32)

    def replay_step_goal(
        self, goals: np.ndarray, frames: np.ndarray | None, i: int
    ) -> np.ndarray | Goal:
        """Replay candidate `i` (of `candidates.replay_candidates`) as this picker's result: the
        clipped vector, with its stored frame in pixel environments."""
        vector = self.clip(goals[i])
        return vector if frames is None else Goal(vector, frames[i])

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass

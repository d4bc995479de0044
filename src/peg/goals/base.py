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

    Subclasses set ``name`` and implement `pick`; `observe` sees every finished training episode.
    Everything a picker remembers goes through `state_dict` so a resumed run picks the same goals.
    """

    name: str = ""

    def __init__(self, cfg: Any, env: GoalEnv) -> None:
        self.cfg = cfg
        self.low = np.asarray(env.goal_low, dtype=np.float32)
        self.high = np.asarray(env.goal_high, dtype=np.float32)

    def pick(self, ctx: PickContext) -> np.ndarray:
        raise NotImplementedError

    def observe(self, episode: dict[str, np.ndarray]) -> None:
        """Called with every finished training episode (the replay dict)."""

    def clip(self, goal: np.ndarray) -> np.ndarray:
        return np.clip(goal, self.low, self.high).astype(np.float32)

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass

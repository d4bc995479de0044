"""The goal-conditioned environment interface every peg environment implements."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.error import ResetNeeded

from peg.errors import GoalError

STATE_IMAGE_SIZE = 256
"""Default side in pixels of `GoalEnv.render_state` images (figures, GIFs)."""


class GoalEnv(gym.Env):
    """A `gymnasium.Env` with goals.

    Observations are dicts: the agent's input under ``"state"`` (float32 vector) or ``"image"``
    (uint8 HxWx3) and ``"goal"`` of the same kind. Goals live in a *goal space* of underlying
    state vectors with bounds ``goal_low``/``goal_high``; ``reset(options={"goal": g})`` sets the
    episode's goal from such a vector (a random evaluation goal when none is given). ``info`` always
    carries ``"state"`` (the underlying state vector, also for pixel variants) and ``"success"``.

    Actions: every env's ``action_space`` is a ``Box`` in [-1, 1] (the policy's range); `step`
    maps an action linearly onto the env's physical range `action_range` (the original's
    ``NormalizeAction``), so every action in [-1, 1] has its own effect (no dead zone). Envs whose
    physical range is [-1, 1] get the action unchanged.
    """

    obs_key: str  # "state" or "image"
    episode_length: int
    goal_low: np.ndarray
    goal_high: np.ndarray
    action_range: tuple[float, float] = (-1.0, 1.0)
    """The physical range (per dimension) onto which `step` maps the actions' [-1, 1]."""

    def eval_goals(self) -> np.ndarray:
        """The fixed evaluation goals, shape (num_goals, goal_dim), in the paper's order."""
        raise NotImplementedError

    def eval_goal(self, index: int, rng: np.random.Generator) -> np.ndarray:
        """The goal of one evaluation episode for evaluation goal ``index``: ``eval_goals()[index]``
        for envs with fixed goals (``rng`` unused); envs whose original draws a goal per episode
        (Point Maze) draw it from ``rng``."""
        return self.eval_goals()[index]

    def goal_groups(self) -> dict[str, range]:
        """Named subsets of the evaluation goals (indices) whose mean success is also reported,
        e.g. ``{"towers3": range(9, 15)}``; none by default."""
        return {}

    def success(self, state: np.ndarray, goal: np.ndarray) -> bool:
        """Whether the underlying ``state`` achieves the goal-space vector ``goal``."""
        raise NotImplementedError

    def goal_observation(self, goal: np.ndarray) -> np.ndarray:
        """The observation-kind version of a goal-space vector (itself for state envs, an image
        for pixel envs)."""
        raise NotImplementedError

    def set_goal(
        self, goal: np.ndarray, observation: np.ndarray | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Replace the current episode's goal without moving the agent; returns (obs, info).
        The driver uses it to pick a goal after seeing the first observation of an episode.
        ``observation``: the goal's stored frame (pixel envs), used as the goal image instead of
        one made from the vector; state envs ignore it (their goal observation is the vector).

        This template suits the envs that use `step`'s: it keeps ``_goal`` and ``_goal_obs``."""
        self._goal = self.checked_goal(goal)
        self._goal_obs = self.goal_view(self._goal, observation)
        state = self.state
        return self._observation(state), self._info(state)

    def goal_view(self, goal: np.ndarray, observation: np.ndarray | None) -> np.ndarray:
        """The goal observation of a pixel env: the given stored frame, checked against the goal
        image space, or `goal_observation` of the vector."""
        if observation is None:
            return self.goal_observation(goal)
        space = self.observation_space["goal"]
        frame = np.asarray(observation)
        if frame.shape != space.shape or frame.dtype != space.dtype:
            raise ValueError(
                f"goal observation must have shape {space.shape} and dtype {space.dtype}, "
                f"got {frame.shape} {frame.dtype}"
            )
        return frame.copy()

    def render_state(
        self, state: np.ndarray, goal: np.ndarray | None = None, size: int = STATE_IMAGE_SIZE
    ) -> np.ndarray:
        """A human-viewable uint8 (size, size, 3) image of an underlying state (``info["state"]``,
        also a goal-space vector of the same shape), with a marker for ``goal`` where the env can
        draw one cheaply. For figures: it never touches the running episode."""
        raise NotImplementedError(
            f"{type(self).__name__} cannot render an underlying state (no render_state)"
        )

    def position_map(self, size: int = STATE_IMAGE_SIZE) -> tuple[np.ndarray, tuple] | None:
        """A top-down uint8 image of the world on which state dimensions 0 and 1 are x-y
        positions, with its extent ``(x_min, x_max, y_min, y_max)``; None where the env has none
        (figures then plot every state dimension over time instead of a path)."""
        return None

    def checked_state(self, state: np.ndarray) -> np.ndarray:
        """A finite float64 state vector of the goal space's shape (for `render_state`)."""
        return self._goal_space_vector(state, "state", np.float64)

    def _goal_space_vector(self, value: np.ndarray, name: str, dtype: type) -> np.ndarray:
        """`value` as a `dtype` array, checked to be finite and of the goal space's shape."""
        array = np.asarray(value, dtype=dtype)
        shape = np.shape(self.goal_low)
        if array.shape != shape or not np.isfinite(array).all():
            raise ValueError(f"{name} must be a finite vector of shape {shape}, got {array!r}")
        return array

    def state_to_goal(self, state: np.ndarray) -> np.ndarray:
        """Map an underlying state to the goal space (identity where G = S)."""
        return np.asarray(state, dtype=np.float32)

    @staticmethod
    def goal_from_options(options: dict[str, Any] | None) -> np.ndarray | None:
        if options and options.get("goal") is not None:
            return np.asarray(options["goal"], dtype=np.float32)
        return None

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Check the action's shape, advance the simulator (`_advance`) by its `physical_action`
        and count the step; reward 1 on success, never terminated, truncated after
        `episode_length` steps.

        Subclasses using it keep `_steps` (None until the first reset, when `step` raises
        `ResetNeeded`) and `state`, and may override `_info(state)` and `_observation(state)`."""
        if self._steps is None:
            raise ResetNeeded(f"{type(self).__name__}: call reset() before step()")
        action = np.asarray(action, dtype=np.float64)
        shape = self.action_space.shape
        if action.shape != shape:
            raise ValueError(f"action must have shape {shape}, got {action.shape}")
        self._advance(self.physical_action(action))
        self._steps += 1
        state = self.state
        info = self._info(state)
        reward = 1.0 if info["success"] else 0.0
        return self._observation(state), reward, False, self._steps >= self.episode_length, info

    def _observation(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """The observation dict of a state env (pixel envs override it with their image)."""
        return {"state": state.copy(), "goal": self._goal_obs.copy()}

    def _info(self, state: np.ndarray) -> dict[str, Any]:
        """The info dict `step` and `set_goal` return: the state and the success rule."""
        return {"state": state, "success": self.success(state, self._goal)}

    def physical_action(self, action: np.ndarray) -> np.ndarray:
        """The physical action (float64) of an action in [-1, 1]: mapped linearly onto
        `action_range`, exactly the action itself where that is [-1, 1]. Actions outside the
        action space are first clipped to it (the policy's and the random prefill's lie inside)."""
        low, high = self.action_range
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        return (high + low) / 2 + (high - low) / 2 * action

    def _advance(self, action: np.ndarray) -> None:
        """Move the simulator by one agent step: ``action`` is the physical action (float64, of
        the action space's shape, within `action_range`)."""
        raise NotImplementedError

    def reset_goal(self, options: dict[str, Any] | None) -> np.ndarray:
        """The goal of a new episode: ``options["goal"]`` or a random evaluation goal."""
        goal = self.goal_from_options(options)
        if goal is None:
            goals = self.eval_goals()
            goal = goals[self.np_random.integers(len(goals))]
        return goal

    def checked_goal(self, goal: np.ndarray) -> np.ndarray:
        """A goal-space vector validated for shape and finiteness and to lie within the goal
        bounds (`GoalError` otherwise; pickers clip their goals to them)."""
        goal = self._goal_space_vector(goal, "goal", np.float32)
        outside = (goal < self.goal_low) | (goal > self.goal_high)
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            raise GoalError(
                f"goal {goal.tolist()} is outside the goal bounds in dimension {i}: "
                f"{goal[i]} not in [{self.goal_low[i]}, {self.goal_high[i]}]"
            )
        return goal

    def feasible_goal(self, goal: np.ndarray) -> np.ndarray:
        """A picked goal (clipped to the goal bounds) made acceptable to `set_goal`: unchanged
        here; envs with unreachable parts of the goal box (a Point Maze layout with walled-off
        cells) move it to a reachable place."""
        return np.asarray(goal, dtype=np.float32)

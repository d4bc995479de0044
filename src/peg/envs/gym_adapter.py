"""Any gymnasium goal env as a peg `GoalEnv` (``--env gym:ID``).

The protocol an env must follow (gymnasium-robotics' and SB3 ``HerReplayBuffer``'s convention):

- its observation is a dict with ``observation``, ``achieved_goal`` and ``desired_goal`` (Box
  spaces), its action space a Box with finite bounds, and its registration has a time limit
  (``max_episode_steps``), which is the episode length;
- success: ``info["is_success"]`` (or ``info["success"]``, gymnasium-robotics' mazes) after each
  step, when the env's goal can be set (below); else, and for the first observation of an
  episode, ``compute_reward(achieved, goal, {})`` at least as high as for the goal itself
  (a sparse reward: -1/0 or 0/1);
- goal setting without moving the agent: an attribute ``goal`` (``env.unwrapped.goal``) of the
  desired goal's shape, written before every step (gymnasium-robotics' mazes and Fetch; a maze
  that moves its goal once reached gets it back). Without one, the adapter keeps the goal
  itself and needs ``compute_reward``.

The adapted env: the agent's state is (achieved_goal, observation) as float32; goals live in
the achieved_goal space, and a goal's observation is a state whose achieved_goal part is the
goal, with the observation dimensions that always equal an achieved_goal dimension (Point Maze's
x, y) set to it too and the rest from a reset of the env. Bounds come from the spaces where
they are finite, else from a seeded random-action probe (`probe_bounds`), which the run writes
into its config so that a resume uses the same ones; states are clipped to them. Evaluation goals
are draws of the env's own goal distribution (its reset's desired_goal), fixed by a seed.
Extra ``gymnasium.make`` arguments pass through ``make_kwargs``.
"""

from __future__ import annotations

import contextlib
import importlib
import io
from functools import cache
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from peg.envs.base import STATE_IMAGE_SIZE, GoalEnv
from peg.errors import MissingExtraError, PegError, UnknownNameError

PREFIX = "gym:"
KEYS = ("observation", "achieved_goal", "desired_goal")
SUCCESS_KEYS = ("is_success", "success")
ROBOTICS_PIP = "pip install 'peg[robotics]'"
PROBE_STEPS = 2_000
PROBE_MARGIN = 0.05
"""Measured bounds are widened by this fraction of their range on each side (and by at least
1e-3, so that no dimension has an empty range)."""


class GymEnvError(PegError, ValueError):
    """A gymnasium env that does not follow the goal-env protocol."""


def env_id(name: str) -> str:
    """The gymnasium id of a ``gym:ID`` env name."""
    return name.removeprefix(PREFIX)


def gym_spec(name: str) -> gym.envs.registration.EnvSpec:
    """The gymnasium registration of ``gym:ID``; gymnasium-robotics registers its envs when it is
    imported, so it is imported for an id gymnasium does not know. One-line errors for an
    unknown id (naming the missing extra where gymnasium-robotics is not installed)."""
    gid = env_id(name)
    if not gid:
        raise UnknownNameError("env 'gym:' needs a gymnasium id, e.g. gym:PointMaze_UMaze-v3")
    try:
        return gym.spec(gid)
    except gym.error.Error:
        pass
    try:
        # Its import prints a version notice (farama_notifications) to stderr: one line more
        # on every run and before every one-line error.
        with contextlib.redirect_stderr(io.StringIO()):
            robotics = importlib.import_module("gymnasium_robotics")
    except ImportError:
        raise UnknownNameError(
            f"unknown gymnasium env id {gid!r} (gymnasium-robotics, whose envs register on "
            f"import, is not installed: {ROBOTICS_PIP})"
        ) from None
    gym.register_envs(robotics)
    try:
        return gym.spec(gid)
    except gym.error.Error as e:
        raise UnknownNameError(
            f"unknown gymnasium env id {gid!r} ({str(e).splitlines()[0]})"
        ) from None


def episode_length(name: str, make_kwargs: dict[str, Any] | None = None) -> int:
    """The time limit of ``gym:ID``: ``max_episode_steps`` of the make arguments, else of its
    registration."""
    steps = (make_kwargs or {}).get("max_episode_steps") or gym_spec(name).max_episode_steps
    if not steps:
        raise GymEnvError(f"gym env {env_id(name)!r} has no time limit (max_episode_steps)")
    return int(steps)


def _make(gid: str, kwargs: dict[str, Any], render_mode: str | None) -> gym.Env:
    try:
        if render_mode is not None:
            kwargs = {**kwargs, "render_mode": render_mode}
        return gym.make(gid, disable_env_checker=True, **kwargs)
    except ImportError as e:
        raise MissingExtraError(
            f"gym env {gid!r} needs a package that is not installed ({e}); for gymnasium-"
            f"robotics envs: {ROBOTICS_PIP}"
        ) from e
    except TypeError as e:
        raise GymEnvError(f"gym env {gid!r} rejects its arguments {kwargs} ({e})") from e


def _box(space: spaces.Space, key: str, gid: str) -> spaces.Box:
    if not isinstance(space, spaces.Box) or len(space.shape) != 1:
        raise GymEnvError(f"gym env {gid!r}: {key} must be a 1-d Box, got {space}")
    return space


def _finite(space: spaces.Box) -> bool:
    return bool(np.isfinite(space.low).all() and np.isfinite(space.high).all())


def _widen(low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pad = np.maximum(PROBE_MARGIN * (high - low), 1e-3)
    return (low - pad).astype(np.float32), (high + pad).astype(np.float32)


def probe_bounds(env: gym.Env, seed: int, steps: int = PROBE_STEPS) -> dict[str, np.ndarray]:
    """Seeded random actions over ``steps`` steps (reset on termination or truncation): the
    widened (`PROBE_MARGIN`) ranges of the achieved and desired goals (``goal_low/high``) and of
    the state vector (``state_low/high``), and ``duplicates``: for each observation dimension,
    the achieved_goal dimension it always equalled (-1: none)."""
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    goals, states = [], []
    for _ in range(steps):
        goals += [obs["achieved_goal"], obs["desired_goal"]]
        states.append(np.concatenate([obs["achieved_goal"], obs["observation"]]))
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, _ = env.reset()
    goals, states = np.asarray(goals, np.float64), np.asarray(states, np.float64)
    k = goals.shape[1]
    achieved, observation = states[:, :k], states[:, k:]
    same = (observation[:, :, None] == achieved[:, None, :]).all(axis=0)  # (obs dim, k)
    duplicates = np.where(same.any(axis=1), same.argmax(axis=1), -1)
    goal_low, goal_high = _widen(goals.min(0), goals.max(0))
    state_low, state_high = _widen(states.min(0), states.max(0))
    state_low[:k], state_high[:k] = goal_low, goal_high
    return {
        "goal_low": goal_low,
        "goal_high": goal_high,
        "state_low": state_low,
        "state_high": state_high,
        "duplicates": duplicates,
    }


@cache
def _probe(gid: str, kwargs: tuple[tuple[str, Any], ...], seed: int) -> dict[str, np.ndarray]:
    """`probe_bounds` of a fresh env, once per process (it is deterministic)."""
    env = _make(gid, dict(kwargs), None)
    try:
        return probe_bounds(env, seed)
    finally:
        env.close()


class GymGoalEnv(GoalEnv):
    """A gymnasium goal env (module docstring) under peg's `GoalEnv` contract.

    ``goal_low``/``goal_high``/``state_low``/``state_high``: bounds to use (None: the spaces'
    where finite, else measured by `probe_bounds` with ``seed``); ``eval_goals``: the evaluation
    goals (None: ``num_eval_goals`` desired goals of resets seeded ``seed``, ``seed + 1``, ...).
    """

    metadata = {"render_modes": ["rgb_array"]}  # noqa: RUF012 (gymnasium API)

    def __init__(
        self,
        env_id: str,
        make_kwargs: dict[str, Any] | None = None,
        goal_low: np.ndarray | None = None,
        goal_high: np.ndarray | None = None,
        state_low: np.ndarray | None = None,
        state_high: np.ndarray | None = None,
        eval_goals: np.ndarray | None = None,
        num_eval_goals: int = 10,
        seed: int = 0,
        render_mode: str | None = None,
    ) -> None:
        self.env_id = env_id
        name = PREFIX + env_id
        self.episode_length = episode_length(name, make_kwargs)
        self.render_mode = render_mode
        self.env = _make(env_id, dict(make_kwargs or {}), render_mode)
        space = self.env.observation_space
        if not isinstance(space, spaces.Dict):
            raise GymEnvError(
                f"gym env {env_id!r}: observation space is {space}, not a Dict with keys "
                f"{', '.join(KEYS)}"
            )
        missing = [k for k in KEYS if k not in space.spaces]
        if missing:
            raise GymEnvError(
                f"gym env {env_id!r}: observation dict lacks {missing[0]!r} (has "
                f"{', '.join(space.spaces)}; needs {', '.join(KEYS)})"
            )
        boxes = {k: _box(space[k], k, env_id) for k in KEYS}
        if boxes["achieved_goal"].shape != boxes["desired_goal"].shape:
            raise GymEnvError(f"gym env {env_id!r}: achieved_goal and desired_goal differ in shape")
        actions = _box(self.env.action_space, "action space", env_id)
        if not _finite(actions):
            raise GymEnvError(f"gym env {env_id!r}: the action space needs finite bounds")
        self.action_range = (actions.low.astype(np.float64), actions.high.astype(np.float64))
        self.action_space = spaces.Box(-1.0, 1.0, actions.shape, np.float32)
        self._k = boxes["achieved_goal"].shape[0]
        unwrapped = self.env.unwrapped
        self._settable = np.shape(getattr(unwrapped, "goal", None)) == (self._k,)
        self._compute_reward = getattr(unwrapped, "compute_reward", None)
        if not self._settable and self._compute_reward is None:
            raise GymEnvError(
                f"gym env {env_id!r} has neither a settable goal attribute nor compute_reward, "
                "so no goal of peg's can be judged"
            )
        measured = _probe(env_id, tuple(sorted((make_kwargs or {}).items())), seed)
        self._duplicates = measured["duplicates"]

        def bound(given: Any, key: str, finite: np.ndarray | None) -> np.ndarray:
            if given is not None:
                return np.asarray(given, dtype=np.float32)
            return finite if finite is not None else measured[key]

        goal_space = boxes["achieved_goal"]
        state_finite = _finite(goal_space) and _finite(boxes["observation"])
        goal_finite = _finite(goal_space)
        self.goal_low = bound(goal_low, "goal_low", goal_space.low if goal_finite else None)
        self.goal_high = bound(goal_high, "goal_high", goal_space.high if goal_finite else None)
        both = [np.concatenate([goal_space.low, boxes["observation"].low])]
        both.append(np.concatenate([goal_space.high, boxes["observation"].high]))
        self.state_low = bound(state_low, "state_low", both[0] if state_finite else None)
        self.state_high = bound(state_high, "state_high", both[1] if state_finite else None)
        self.goal_low, self.goal_high = (
            b.astype(np.float32) for b in (self.goal_low, self.goal_high)
        )
        self.state_low, self.state_high = (
            b.astype(np.float32) for b in (self.state_low, self.state_high)
        )
        dim = self._k + boxes["observation"].shape[0]
        if self.goal_low.shape != (self._k,) or self.state_low.shape != (dim,):
            raise GymEnvError(
                f"gym env {env_id!r}: given bounds have {self.goal_low.shape[0]} goal and "
                f"{self.state_low.shape[0]} state dimensions, the env {self._k} and {dim}"
            )
        view = spaces.Box(self.state_low, self.state_high, (dim,), np.float32)
        self.observation_space = spaces.Dict({"state": view, "goal": view})
        self.obs_key = "state"
        obs, _ = self.env.reset(seed=seed)
        self._template = self._state(obs)
        if eval_goals is None:
            eval_goals = [
                self.env.reset(seed=seed + i)[0]["desired_goal"] for i in range(num_eval_goals)
            ]
        goals = np.asarray(eval_goals, dtype=np.float32).reshape(-1, self._k)
        self._eval_goals = np.clip(goals, self.goal_low, self.goal_high)
        self._goal = self._eval_goals[0].copy()
        self._goal_obs = self.goal_observation(self._goal)
        self._state_now = self._template
        self._steps: int | None = None

    def _state(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        state = np.concatenate([obs["achieved_goal"], obs["observation"]]).astype(np.float32)
        return np.clip(state, self.state_low, self.state_high)

    @property
    def state(self) -> np.ndarray:
        return self._state_now.copy()

    def eval_goals(self) -> np.ndarray:
        """The evaluation goals (num_goals, goal_dim): draws of the env's goal distribution."""
        return self._eval_goals.copy()

    def checked_state(self, state: np.ndarray) -> np.ndarray:
        """A finite float64 state vector (achieved_goal, observation), or a goal-space vector
        (the figures draw goals as states)."""
        array = np.asarray(state, dtype=np.float64)
        shapes = (self.state_low.shape, self.goal_low.shape)
        if array.shape not in shapes or not np.isfinite(array).all():
            raise ValueError(f"state must be a finite vector of shape {shapes}, got {array!r}")
        return array

    def state_to_goal(self, state: np.ndarray) -> np.ndarray:
        """The achieved_goal part of a state."""
        return np.asarray(state, dtype=np.float32)[: self._k].copy()

    def goal_observation(self, goal: np.ndarray) -> np.ndarray:
        """A state whose achieved_goal part (and the observation dimensions that duplicate it)
        is ``goal``, the rest from a reset of the env."""
        goal = np.asarray(goal, dtype=np.float32)
        obs = self._template.copy()
        obs[: self._k] = goal
        rest = obs[self._k :]
        dup = self._duplicates >= 0
        rest[dup] = goal[self._duplicates[dup]]
        return np.clip(obs, self.state_low, self.state_high)

    def _reward_success(self, achieved: np.ndarray, goal: np.ndarray) -> bool:
        """compute_reward of (achieved, goal) at least that of the goal itself (sparse)."""
        a, g = np.asarray(achieved, np.float64), np.asarray(goal, np.float64)
        return bool(self._compute_reward(a, g, {}) >= self._compute_reward(g, g, {}))

    def success(self, state: np.ndarray, goal: np.ndarray) -> bool:
        """By ``compute_reward`` (module docstring); False where the env has none (its success
        is then known only from a step's info)."""
        if self._compute_reward is None:
            return False
        return self._reward_success(np.asarray(state)[: self._k], goal)

    def _write_goal(self) -> None:
        if self._settable:
            self.env.unwrapped.goal = self._goal.astype(np.float64)

    def set_goal(
        self, goal: np.ndarray, observation: np.ndarray | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        self._goal = self.checked_goal(goal)
        self._goal_obs = self.goal_observation(self._goal)
        self._write_goal()
        state = self.state
        return self._observation(state), self._info(state)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Reset the env (its own start distribution); ``options={"goal": g}`` sets the goal,
        else a random evaluation goal."""
        super().reset(seed=seed)
        obs, _ = self.env.reset(seed=seed)
        self._state_now = self._state(obs)
        self._steps = 0
        return self.set_goal(self.reset_goal(options))

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """One env step toward the goal: reward 1 on success; terminated as the env; truncated
        at its time limit."""
        if self._steps is None:
            raise gym.error.ResetNeeded(f"{self.env_id}: call reset() before step()")
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(
                f"action must have shape {self.action_space.shape}, got {action.shape}"
            )
        self._write_goal()
        obs, _, terminated, truncated, env_info = self.env.step(self.physical_action(action))
        self._steps += 1
        self._state_now = self._state(obs)
        key = next((k for k in SUCCESS_KEYS if k in env_info), None)
        if self._settable and key is not None:
            success = bool(env_info[key])
        else:
            success = self._reward_success(obs["achieved_goal"], self._goal)
        info = {"state": self.state, "success": success}
        done = truncated or self._steps >= self.episode_length
        return self._observation(self.state), float(success), bool(terminated), bool(done), info

    def render(self) -> np.ndarray | None:
        return self.env.render() if self.render_mode == "rgb_array" else None

    def _view(self) -> tuple[float, float, float, float]:
        """A square world extent around goal dimensions 0 and 1."""
        low, high = self.goal_low[:2].astype(np.float64), self.goal_high[:2].astype(np.float64)
        centre, side = (low + high) / 2, float((high - low).max())
        return (
            centre[0] - side / 2,
            centre[0] + side / 2,
            centre[1] - side / 2,
            centre[1] + side / 2,
        )

    def position_map(self, size: int = STATE_IMAGE_SIZE) -> tuple[np.ndarray, tuple] | None:
        """A plain floor over goal dimensions 0-1 (state dimensions 0-1), for 2-d+ goals."""
        if self._k < 2:
            return None
        return np.full((int(size), int(size), 3), 235, np.uint8), self._view()

    def render_state(
        self, state: np.ndarray, goal: np.ndarray | None = None, size: int = STATE_IMAGE_SIZE
    ) -> np.ndarray:
        """The state's achieved goal (red) and the goal (green) as dots on `position_map`."""
        from peg.envs.pointmaze import AGENT_COLOR, GOAL_COLOR, disc_pixels

        found = self.position_map(size)
        if found is None:
            raise NotImplementedError(f"{self.env_id}: goals of 1 dimension have no picture")
        image, view = found
        radius = size / 40
        pos = self.checked_state(state)[:2]
        if goal is not None:
            g = np.asarray(goal, np.float64)[:2]
            image[disc_pixels(g[None], size, radius, view)[1:]] = GOAL_COLOR
        image[disc_pixels(pos[None], size, radius, view)[1:]] = AGENT_COLOR
        return image

    def close(self) -> None:
        self.env.close()

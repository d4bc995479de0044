"""Walker: the dm_control planar walker with 9-d joint-position goals.

The physics is dm_control's suite walker (the model of its ``walk`` task): 9 joints, qpos order
``rootz, rootx, rooty, right_hip, right_knee, right_ankle, left_hip, left_knee, left_ankle``
(``rootz`` is the torso height relative to 1.3 m, ``rootx`` the forward position, ``rooty`` the
pitch). Observation and goal are this qpos. Each episode starts like dm_control's: limited
joints uniform in their range, the pitch uniform in [-pi, pi], the walker dropped from its
initial height. Actions are the 6 motor commands in [-1, 1]; one agent step is 2 control steps
of 0.025 s (action repeat 2, 20 physics steps of 0.0025 s); episodes truncate after 150 agent
steps and never terminate.

Evaluation goals: the standing pose ``[-0.15, 0, 0.34, 0.74, -1.34, 0, 1.1, -0.66, -0.1]`` with
the forward position (qpos[1], ``rootx``) replaced by -12, -6, 6 and 12 m, the distances on the
project page (the original code's lists moved through several sets; 4 goals matches the
paper's "10 x 4" evaluation). Success: |x - goal x| < 0.1 m; the other dimensions are not
judged.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

# First: it chooses the headless GL backend before anything imports mujoco.
from peg.envs.mujoco_render import Marker, OffscreenRenderer, StateRenderer  # isort: skip
from peg.envs.base import STATE_IMAGE_SIZE, GoalEnv

# dm_control is imported only after peg.envs.mujoco_render has chosen the GL backend (an import
# at the top would be sorted above it).

STAND_POSE = np.array([-0.15, 0.0, 0.34, 0.74, -1.34, 0.0, 1.1, -0.66, -0.1], np.float32)
GOAL_DISTANCES = (-12.0, -6.0, 6.0, 12.0)
X_INDEX = 1  # qpos[1] is rootx; qpos[0] is the height
SUCCESS_DISTANCE = 0.1
EPISODE_LENGTH = 150
ACTION_REPEAT = 2
# Goal bounds: height from lying (about -1.2) to a small jump; x a little beyond the farthest
# goals; pitch one turn; the six leg joints their model ranges (filled in from the model).
X_LIMIT = 15.0
HEIGHT_RANGE = (-1.3, 0.3)
# render_state's goal marker: a translucent green post at the goal's x (the side camera tracks
# the walker, so it shows when the walker is within about 1.5 m of it).
GOAL_POST_HEIGHT = 1.4
GOAL_RGBA = (0.1, 0.8, 0.2, 0.45)


def eval_goals() -> np.ndarray:
    goals = np.repeat(STAND_POSE[None], len(GOAL_DISTANCES), axis=0)
    goals[:, X_INDEX] = GOAL_DISTANCES
    return goals


class WalkerEnv(GoalEnv):
    """The ``walker`` goal environment (state observations; ``render()`` gives a ``render_size``
    frame from the side camera with ``render_mode="rgb_array"``)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}  # noqa: RUF012 (gymnasium API)

    def __init__(self, render_mode: str | None = None, render_size: int = 64) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unsupported render_mode {render_mode!r}; use None or 'rgb_array'")
        from dm_control.suite import walker as dm_walker

        self.render_mode = render_mode
        self.physics = dm_walker.Physics.from_xml_string(*dm_walker.get_model_and_assets())
        self._substeps = ACTION_REPEAT * round(
            dm_walker._CONTROL_TIMESTEP / self.physics.model.opt.timestep
        )
        self._renderer = OffscreenRenderer(self.physics.model.ptr, render_size, camera="side")
        self._state_renderer = StateRenderer(self.physics.model.ptr, camera="side")
        self.obs_key = "state"
        self.episode_length = EPISODE_LENGTH
        joint_range = self.physics.model.jnt_range[3:].astype(np.float32)
        self.goal_low = np.array(
            [HEIGHT_RANGE[0], -X_LIMIT, -np.pi, *joint_range[:, 0]], dtype=np.float32
        )
        self.goal_high = np.array(
            [HEIGHT_RANGE[1], X_LIMIT, np.pi, *joint_range[:, 1]], dtype=np.float32
        )
        # Finite observation bounds: the world model normalises states by them. They hold in
        # practice, not by construction (qpos is reported unclipped): height and x with a margin,
        # two turns of pitch, the leg joints their ranges plus 0.5 rad (the soft limits are passed
        # by up to 0.37 rad in 30 episodes of random actions).
        obs_margin = np.array([0.2, 5.0, np.pi, *[0.5] * 6], dtype=np.float32)
        obs_low = self.goal_low - obs_margin
        obs_high = self.goal_high + obs_margin
        view = spaces.Box(obs_low, obs_high, (9,), np.float32)
        self.observation_space = spaces.Dict({"state": view, "goal": view})
        self.action_space = spaces.Box(-1.0, 1.0, (6,), np.float32)
        self._goal = eval_goals()[0]
        self._goal_obs = self._goal.copy()
        self._steps = 0

    def eval_goals(self) -> np.ndarray:
        """The 4 standing-pose goals at x = -12, -6, 6, 12 m, shape (4, 9)."""
        return eval_goals()

    def success(self, state: np.ndarray, goal: np.ndarray) -> bool:
        """|x - goal x| < 0.1 m (x = qpos[1])."""
        return bool(abs(float(state[X_INDEX]) - float(goal[X_INDEX])) < SUCCESS_DISTANCE)

    def goal_observation(self, goal: np.ndarray) -> np.ndarray:
        return np.asarray(goal, dtype=np.float32).copy()

    @property
    def state(self) -> np.ndarray:
        return self.physics.data.qpos.astype(np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """dm_control's walker start (random joints and pitch, dropped from 1.3 m).
        ``options={"goal": qpos}`` sets the goal; otherwise a random evaluation goal."""
        from dm_control.suite.utils import randomizers

        super().reset(seed=seed)
        random = np.random.RandomState(self.np_random.integers(2**31))
        with self.physics.reset_context():
            randomizers.randomize_limited_and_rotational_joints(self.physics, random)
        self._steps = 0
        return self.set_goal(self.reset_goal(options))

    def _advance(self, action: np.ndarray) -> None:
        self.physics.set_control(action)
        self.physics.step(self._substeps)

    def render(self) -> np.ndarray | None:
        """A ``render_size`` square RGB frame from the side camera (``render_mode="rgb_array"``)."""
        if self.render_mode != "rgb_array":
            return None
        return self.render_frame()

    def render_frame(self) -> np.ndarray:
        """The side-camera frame whatever the render mode (benchmarks, figures)."""
        return self._renderer.render(self.physics.data.ptr)

    def render_state(
        self, state: np.ndarray, goal: np.ndarray | None = None, size: int = STATE_IMAGE_SIZE
    ) -> np.ndarray:
        """The walker at joint positions ``state`` (9,) from the side camera, a green post at the
        goal's forward position."""
        qpos = self.checked_state(state)
        markers = []
        if goal is not None:
            x = float(self.checked_state(goal)[X_INDEX])
            half = GOAL_POST_HEIGHT / 2
            markers.append(Marker("cylinder", (x, 0.0, half), (0.03, half, 0.0), GOAL_RGBA))

        def write(data: Any) -> None:
            data.qpos[:] = qpos

        return self._state_renderer.render(write, size, markers)

    def close(self) -> None:
        self._renderer.close()
        self._state_renderer.close()

"""Ant Maze: gymnasium's MuJoCo ant in the PEG paper's 5x6 maze, 29-d state goals.

The model is gymnasium's ``ant.xml`` asset (the v4 ant: torso on a free joint, 8 hinge joints,
8 motors with gear 150 and control range [-1, 1], RK4 at 0.01 s) with the maze's walls added:
cells of 2 m, rows (y = 2 * (row - 1)) ``11111 / 1r001 / 11101 / 10001 / 10111 / 11111``, walls 1 m
tall. The free corridor runs (0,0) -> (4,0) -> (4,4) -> (0,4) -> (0,6). One agent step is 5
physics steps (0.05 s, as gymnasium's Ant); episodes truncate after 500 steps and never
terminate. Each episode starts at the standing pose at (0, 0) with gymnasium's noise (qpos
uniform +-0.1, the quaternion then normalised; qvel normal 0.1).

Observation and goal: ``qpos`` (15: xyz, orientation quaternion, 8 joints) and ``qvel`` (14).
Evaluation goals: 8 locations (0,.2) (2,.2) (4,.2) (4,2.2) (4,4.2) (2,4.2) (0,4.2) (0,6.2) x 4
headings (yaw 0, 90, 180, 270 degrees, in that order per location) of a fixed standing pose with
zero velocity. Success: xy distance to the goal below 1.0.

gymnasium-robotics' AntMaze (the original's base) is not used. It does run here: 1.4.2's
``AntMaze_UMaze-v5`` with this map as ``maze_map`` stepped 100 random actions on mujoco 4.0.1
(2026-12-15). It cannot take this task's 2 m cells and 1 m walls: its constructor fixes
``maze_size_scaling=4`` and ``maze_height=0.5`` (4 m cells, walls 0.5 x 4 = 2 m tall). It also
centres the maze on the origin, draws start and goal cells at reset and keeps x and y out of its
observation. This model is those 22 wall boxes
added to the ant gymnasium already ships, with no extra dependency.
"""

from __future__ import annotations

from importlib import resources
from typing import Any

import numpy as np
from gymnasium import spaces

# First: it chooses the headless GL backend before anything imports mujoco.
from peg.envs.mujoco_render import Marker, OffscreenRenderer, StateRenderer  # isort: skip
import mujoco  # isort: skip
from peg.envs.base import STATE_IMAGE_SIZE, GoalEnv

MAZE = (
    "11111",
    "1r001",
    "11101",
    "10001",
    "10111",
    "11111",
)
CELL = 2.0
WALL_HEIGHT = 1.0
FRAME_SKIP = 5
EPISODE_LENGTH = 500
SUCCESS_DISTANCE = 1.0
LOCATIONS = ((0, 0.2), (2, 0.2), (4, 0.2), (4, 2.2), (4, 4.2), (2, 4.2), (0, 4.2), (0, 6.2))
HEADINGS_DEG = (0, 90, 180, 270)
# gymnasium's init_qpos of the ant (torso at 0.55 m, legs spread); the standing pose of the goals
# and of the start.
INIT_QPOS = np.array([0, 0, 0.55, 1, 0, 0, 0, 0, 1, 0, -1, 0, -1, 0, 1], np.float64)
# Bounds (observation and goal): the maze's inner extent, torso height 0-1.5 m, quaternion
# components [-1, 1], joints their ranges plus 0.3 rad, velocities as measured under random
# actions with a margin (they hold in practice, not by construction: states are not clipped).
XY_LOW, XY_HIGH = (-CELL / 2, -CELL / 2), (4 + CELL / 2, 6 + CELL / 2)
BASE_VEL_LIMIT = (5.0, 5.0, 5.0, 15.0, 15.0, 15.0)
JOINT_VEL_LIMIT = 30.0
# render_state's goal marker: the success disc (radius SUCCESS_DISTANCE) on the floor, translucent.
GOAL_RGBA = (0.1, 0.8, 0.2, 0.5)


def ant_maze_xml() -> str:
    """gymnasium's ant.xml with the maze's walls and a top-down camera."""
    ant = resources.files("gymnasium.envs.mujoco").joinpath("assets/ant.xml").read_text()
    walls = []
    for row, line in enumerate(MAZE):
        for col, cell in enumerate(line):
            if cell == "1":
                x, y = (col - 1) * CELL, (row - 1) * CELL
                walls.append(
                    f'<geom name="wall_{row}_{col}" type="box" pos="{x} {y} {WALL_HEIGHT / 2}" '
                    f'size="{CELL / 2} {CELL / 2} {WALL_HEIGHT / 2}" conaffinity="1" '
                    'contype="1" rgba="0.7 0.5 0.3 1"/>'
                )
    walls.append('<camera name="top" pos="2 3 14" xyaxes="1 0 0 0 1 0" fovy="45"/>')
    return ant.replace("</worldbody>", "\n".join(walls) + "\n</worldbody>")


def standing_pose(x: float, y: float, yaw_deg: float) -> np.ndarray:
    """The 29-d standing state at (x, y) facing ``yaw_deg`` with zero velocity."""
    qpos = INIT_QPOS.copy()
    qpos[:2] = x, y
    half = np.deg2rad(yaw_deg) / 2
    qpos[3:7] = np.cos(half), 0, 0, np.sin(half)
    return np.concatenate([qpos, np.zeros(14)]).astype(np.float32)


def eval_goals() -> np.ndarray:
    return np.stack([standing_pose(x, y, h) for x, y in LOCATIONS for h in HEADINGS_DEG])


class AntMazeEnv(GoalEnv):
    """The ``antmaze`` goal environment (state observations; ``render()`` gives a ``render_size``
    top-down frame with ``render_mode="rgb_array"``)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}  # noqa: RUF012 (gymnasium API)

    def __init__(self, render_mode: str | None = None, render_size: int = 64) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unsupported render_mode {render_mode!r}; use None or 'rgb_array'")
        self.render_mode = render_mode
        self.model = mujoco.MjModel.from_xml_string(ant_maze_xml())
        self.data = mujoco.MjData(self.model)
        self._renderer = OffscreenRenderer(self.model, render_size, camera="top")
        self._state_renderer = StateRenderer(self.model, camera="top")
        self.obs_key = "state"
        self.episode_length = EPISODE_LENGTH
        joints = self.model.jnt_range[1:].astype(np.float64)
        base_vel = np.asarray(BASE_VEL_LIMIT)
        joint_vel = np.full(8, JOINT_VEL_LIMIT)
        low = np.concatenate([XY_LOW, [0.0], [-1.0] * 4, joints[:, 0] - 0.3, -base_vel, -joint_vel])
        high = np.concatenate([XY_HIGH, [1.5], [1.0] * 4, joints[:, 1] + 0.3, base_vel, joint_vel])
        self.goal_low = low.astype(np.float32)
        self.goal_high = high.astype(np.float32)
        view = spaces.Box(self.goal_low, self.goal_high, (29,), np.float32)
        self.observation_space = spaces.Dict({"state": view, "goal": view})
        self.action_space = spaces.Box(-1.0, 1.0, (8,), np.float32)
        self._goal = eval_goals()[0]
        self._goal_obs = self._goal.copy()
        self._steps = 0

    def eval_goals(self) -> np.ndarray:
        """The 32 goals (32, 29): 8 locations x 4 headings, standing, zero velocity."""
        return eval_goals()

    def success(self, state: np.ndarray, goal: np.ndarray) -> bool:
        """xy distance below 1.0."""
        diff = np.asarray(state, np.float64)[:2] - np.asarray(goal, np.float64)[:2]
        return bool(np.linalg.norm(diff) < SUCCESS_DISTANCE)

    def goal_observation(self, goal: np.ndarray) -> np.ndarray:
        return np.asarray(goal, dtype=np.float32).copy()

    @property
    def state(self) -> np.ndarray:
        return np.concatenate([self.data.qpos, self.data.qvel]).astype(np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """The standing pose at (0, 0) plus noise. ``options={"goal": state}`` sets the goal;
        otherwise a random evaluation goal."""
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = INIT_QPOS + self.np_random.uniform(-0.1, 0.1, self.model.nq)
        self.data.qpos[3:7] /= np.linalg.norm(self.data.qpos[3:7])  # a unit quaternion
        self.data.qvel[:] = 0.1 * self.np_random.standard_normal(self.model.nv)
        mujoco.mj_forward(self.model, self.data)
        self._steps = 0
        return self.set_goal(self.reset_goal(options))

    def _advance(self, action: np.ndarray) -> None:
        self.data.ctrl[:] = action
        mujoco.mj_step(self.model, self.data, nstep=FRAME_SKIP)

    def render(self) -> np.ndarray | None:
        """A ``render_size`` square RGB top-down frame (``render_mode="rgb_array"``)."""
        if self.render_mode != "rgb_array":
            return None
        return self.render_frame()

    def render_frame(self) -> np.ndarray:
        """The top-down frame whatever the render mode (benchmarks, figures)."""
        return self._renderer.render(self.data)

    def render_state(
        self, state: np.ndarray, goal: np.ndarray | None = None, size: int = STATE_IMAGE_SIZE
    ) -> np.ndarray:
        """The maze from the top camera with the ant posed at ``state`` (29,; its quaternion
        normalised) and the goal's success disc (radius 1.0) in green."""
        state = self.checked_state(state)
        qpos = state[: self.model.nq].copy()
        norm = np.linalg.norm(qpos[3:7])
        qpos[3:7] = qpos[3:7] / norm if norm > 0 else (1.0, 0.0, 0.0, 0.0)
        markers = []
        if goal is not None:
            x, y = self.checked_state(goal)[:2]
            markers.append(Marker("cylinder", (x, y, 0.02), (SUCCESS_DISTANCE, 0.02, 0), GOAL_RGBA))

        def write(data: mujoco.MjData) -> None:
            data.qpos[:] = qpos

        return self._state_renderer.render(write, size, markers)

    def close(self) -> None:
        self._renderer.close()
        self._state_renderer.close()

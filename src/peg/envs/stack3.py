"""3-Block Stack: a parallel gripper and three 5 cm cubes in a near-2D slab (``stack3``,
``stack3-pixel``).

The MuJoCo model is this project's own (gymnasium-robotics' Fetch fails on mujoco 4 and has no
block stacking); its geometry follows the original task:

- **Table** with its top at z = 0.40; **three cubes** of 5 cm (0.1 kg; red, green, blue) start
  on it at x = 1.33 and y = 0.65, 0.85, 0.75 (block 0, 1, 2). **Transparent walls** (inner faces
  at x 1.27 / 1.39 and y 0.61 / 0.89) keep the cubes in the slab; they touch only the cubes.
- **Gripper**: a palm and two fingers closing along y, on three slide joints driven by position
  actuators (gravity compensated). The *grip point* (between the fingertips' centres) is the
  gripper position; its joint ranges are the original's end-effector slab x 1.30-1.36,
  y 0.64-0.86, z 0.42-0.59. Each finger is a slide joint (0 = closed at the centre line,
  0.045 m = open) with a force-limited position actuator.
- **Action** (4,) in [-1, 1]: the grip point's target is its current position plus 0.05 m x
  (dx, dy, dz), clipped to the slab; ``grip`` sets both finger targets to (grip + 1) / 2 x 0.045 m
  (+1 open, -1 closed). One agent step is 20 physics steps of 2 ms (Fetch's 0.04 s).
- **Physics** tuned so a tower of three stands and a grasped cube does not slip: elliptic friction
  cones with impratio 10, friction 1, torsional friction (condim 4) on cubes and fingers, stiff
  contacts (solref 0.004, solimp 0.95-0.99), implicit-fast integration.

Observation and goal (``state``, 14-d float32): grip point xyz, the 2 finger joints, 3 x cube xyz,
min-max normalised to the workspace `RAW_LOW` .. `RAW_HIGH` and clipped to [0, 1] (the clip only
removes contact penetration of about a millimetre: the joint ranges and walls keep every
coordinate inside the workspace). Episodes last 150 steps and start at the same state (gripper
open at (1.33, 0.75, 0.55), cubes at their start); they never terminate.

Evaluation goals (`peg.envs.stack3_goals`): 3 picks to the centre, 6 two-cube towers, 6
three-cube towers (goals 9-14, the ``towers3`` metric). Success: the grip point and every cube
within 0.03 m (Euclidean, in metres) of the goal's; finger positions are not judged.

``stack3-pixel`` (``pixel=True``) observes 64x64 RGB frames from the fixed ``front`` camera
(shadows off) and its goals are frames rendered from the goal states (cubes upright); success is
still judged on the state (``info["state"]``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

# First: it chooses the headless GL backend before anything imports mujoco.
from peg.envs.mujoco_render import Marker, OffscreenRenderer, StateRenderer  # isort: skip
import mujoco  # isort: skip
from peg.envs.base import STATE_IMAGE_SIZE, GoalEnv

EPISODE_LENGTH = 150
FRAME_SKIP = 20
TIMESTEP = 0.002
ACTION_SCALE = 0.05
SUCCESS_DISTANCE = 0.03
IMAGE_SIZE = 64
NUM_BLOCKS = 3
BLOCK_HALF = 0.025
TABLE_TOP = 0.40
BLOCK_X = 1.33
BLOCK_START_Y = (0.65, 0.85, 0.75)
FINGER_OPEN = 0.045
FINGER_KP = 1000
FINGER_FORCE = 30
# The end-effector slab of the original task (grip point x, y, z).
SLAB_LOW = np.array([1.30, 0.64, 0.42])
SLAB_HIGH = np.array([1.36, 0.86, 0.59])
SLAB_CENTER = (SLAB_LOW + SLAB_HIGH) / 2
GRIPPER_START = np.array([1.33, 0.75, 0.55])
# Inner faces of the walls.
WALL_X = (1.27, 1.39)
WALL_Y = (0.61, 0.89)
WALL_TOP = 0.75
# Workspace of each coordinate (metres): the slab, the finger joint range, and the positions a
# cube's centre can take inside the walls (half a cube from each wall, at most 0.70 m high).
_BLOCK_LOW = [WALL_X[0] + BLOCK_HALF, WALL_Y[0] + BLOCK_HALF, TABLE_TOP + BLOCK_HALF]
_BLOCK_HIGH = [WALL_X[1] - BLOCK_HALF, WALL_Y[1] - BLOCK_HALF, 0.70]
RAW_LOW = np.array([*SLAB_LOW, 0.0, 0.0, *(_BLOCK_LOW * NUM_BLOCKS)])
RAW_HIGH = np.array([*SLAB_HIGH, FINGER_OPEN, FINGER_OPEN, *(_BLOCK_HIGH * NUM_BLOCKS)])
STATE_DIM = 14
BLOCK_COLORS = ("0.85 0.15 0.15 1", "0.15 0.7 0.2 1", "0.15 0.3 0.9 1")
# render_state's goal marker: each cube's goal position as a translucent cube of its colour
# (slightly larger, so a reached goal shows as a halo) and the goal grip point as a yellow dot.
GOAL_ALPHA = 0.3
GOAL_SCALE = 1.15
GRIP_GOAL_RGBA = (1.0, 0.85, 0.0, 0.8)


def stack3_xml() -> str:
    """The MJCF model: table, walls, three cubes, the gripper and the ``front`` camera."""
    cx, cy, cz = SLAB_CENTER
    lo, hi = SLAB_LOW - SLAB_CENTER, SLAB_HIGH - SLAB_CENTER
    mid_x, mid_y = sum(WALL_X) / 2, sum(WALL_Y) / 2
    half_x, half_y = (WALL_X[1] - WALL_X[0]) / 2, (WALL_Y[1] - WALL_Y[0]) / 2
    wall_z = (TABLE_TOP + WALL_TOP) / 2
    wall_h = (WALL_TOP - TABLE_TOP) / 2
    t = 0.005  # wall half thickness
    walls = [
        (mid_x, WALL_Y[0] - t, t + half_x, t),
        (mid_x, WALL_Y[1] + t, t + half_x, t),
        (WALL_X[0] - t, mid_y, t, half_y),
        (WALL_X[1] + t, mid_y, t, half_y),
    ]
    wall_geoms = "\n".join(
        f'<geom class="wall" pos="{x} {y} {wall_z}" size="{sx} {sy} {wall_h}"/>'
        for x, y, sx, sy in walls
    )
    blocks = "\n".join(
        f'<body name="block{i}" pos="{BLOCK_X} {y} {TABLE_TOP + BLOCK_HALF}">'
        f'<freejoint name="block{i}"/><geom class="block" rgba="{BLOCK_COLORS[i]}"/></body>'
        for i, y in enumerate(BLOCK_START_Y)
    )
    fingers = "\n".join(
        f'<body name="finger_{side}" gravcomp="1"><joint name="finger_{side}" type="slide" '
        f'axis="0 {sign} 0" range="0 {FINGER_OPEN}" damping="12"/>'
        f'<geom class="finger" pos="0 {sign * 0.005} 0"/></body>'
        for side, sign in (("left", 1), ("right", -1))
    )
    gripper_joints = "\n".join(
        f'<joint name="grip_{a}" type="slide" axis="{axis}" range="{lo[i]} {hi[i]}" damping="60"/>'
        for i, (a, axis) in enumerate((("x", "1 0 0"), ("y", "0 1 0"), ("z", "0 0 1")))
    )
    arm_actuators = "\n".join(
        f'<position joint="grip_{a}" kp="8000" ctrlrange="{lo[i]} {hi[i]}" forcerange="-100 100"/>'
        for i, a in enumerate("xyz")
    )
    finger_actuators = "\n".join(
        f'<position joint="finger_{side}" kp="{FINGER_KP}" ctrlrange="0 {FINGER_OPEN}" '
        f'forcerange="-{FINGER_FORCE} {FINGER_FORCE}"/>'
        for side in ("left", "right")
    )
    return f"""
<mujoco model="peg_stack3">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP}" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <visual><global offwidth="256" offheight="256"/><quality shadowsize="0"/></visual>
  <default>
    <geom solref="0.004 1" solimp="0.95 0.99 0.001" friction="1 0.02 0.0001"/>
    <joint solreflimit="0.004 1" solimplimit="0.95 0.99 0.001"/>
    <default class="block">
      <geom type="box" size="{BLOCK_HALF} {BLOCK_HALF} {BLOCK_HALF}" mass="0.1" condim="4"
            contype="3" conaffinity="3"/>
    </default>
    <default class="wall">
      <geom type="box" rgba="0.6 0.8 1 0.12" contype="2" conaffinity="2"/>
    </default>
    <default class="finger">
      <geom type="box" size="0.012 0.005 0.022" mass="0.05" condim="4" rgba="0.3 0.3 0.3 1"/>
    </default>
  </default>
  <asset>
    <texture name="sky" type="skybox" builtin="flat" rgb1="0.85 0.85 0.85" width="8" height="8"/>
  </asset>
  <worldbody>
    <light pos="1.8 0.75 1.5" dir="-0.5 0 -1" directional="true" diffuse="0.7 0.7 0.7"/>
    <geom name="floor" type="plane" size="2 2 0.1" pos="1.33 0.75 0" rgba="0.5 0.5 0.5 1"/>
    <geom name="table" type="box" pos="1.33 0.75 {TABLE_TOP / 2}" size="0.25 0.4 {TABLE_TOP / 2}"
          rgba="0.55 0.4 0.3 1"/>
    {wall_geoms}
    {blocks}
    <body name="gripper" pos="{cx} {cy} {cz}" gravcomp="1">
      {gripper_joints}
      <site name="grip" size="0.004" rgba="1 1 0 0"/>
      <geom name="palm" type="box" pos="0 0 0.04" size="0.02 0.065 0.008" mass="0.05"
            rgba="0.4 0.4 0.45 1"/>
      {fingers}
    </body>
    <camera name="front" pos="1.91 0.75 0.655" xyaxes="0 1 0 -0.259 0 0.966" fovy="32"/>
  </worldbody>
  <contact><exclude body1="finger_left" body2="finger_right"/></contact>
  <equality><joint joint1="finger_left" joint2="finger_right" solref="0.004 1"/></equality>
  <actuator>
    {arm_actuators}
    {finger_actuators}
  </actuator>
</mujoco>
"""


def normalize(raw: np.ndarray) -> np.ndarray:
    """Metres (..., 14) -> workspace units in [0, 1] (float32)."""
    unit = (np.asarray(raw, np.float64) - RAW_LOW) / (RAW_HIGH - RAW_LOW)
    return np.clip(unit, 0.0, 1.0).astype(np.float32)


def denormalize(state: np.ndarray) -> np.ndarray:
    """Workspace units (..., 14) -> metres (float64)."""
    return RAW_LOW + np.asarray(state, np.float64) * (RAW_HIGH - RAW_LOW)


def object_positions(raw: np.ndarray) -> np.ndarray:
    """The grip point and the three cubes (..., 4, 3) of a raw state (the judged positions)."""
    raw = np.asarray(raw, np.float64)
    return np.concatenate([raw[..., None, :3], raw[..., 5:].reshape(*raw.shape[:-1], 3, 3)], -2)


def goal_error(state: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The largest of the grip-point and cube distances (metres) between normalised states and
    goals (..., 14), broadcast against each other; success is below `SUCCESS_DISTANCE`."""
    diff = object_positions(denormalize(state)) - object_positions(denormalize(goal))
    return np.linalg.norm(diff, axis=-1).max(-1)


class Stack3Sim:
    """The MuJoCo model and data of the task, reading and writing raw 14-d states."""

    def __init__(self) -> None:
        self.model = mujoco.MjModel.from_xml_string(stack3_xml())
        self.data = mujoco.MjData(self.model)
        joint = self.model.joint
        self._grip_qpos = np.array([joint(f"grip_{a}").qposadr[0] for a in "xyz"])
        self._finger_qpos = np.array([joint(f"finger_{s}").qposadr[0] for s in ("left", "right")])
        self._block_qpos = np.array([joint(f"block{i}").qposadr[0] for i in range(NUM_BLOCKS)])
        self._block_qvel = np.array([joint(f"block{i}").dofadr[0] for i in range(NUM_BLOCKS)])
        self._site = self.model.site("grip").id

    def raw_state(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """Grip point xyz, finger joints, cube centres (14,) in metres."""
        data = self.data if data is None else data
        grip = SLAB_CENTER + data.qpos[self._grip_qpos]
        blocks = [data.qpos[a : a + 3] for a in self._block_qpos]
        return np.concatenate([grip, data.qpos[self._finger_qpos], *blocks])

    def set_raw_state(self, raw: np.ndarray, data: mujoco.MjData | None = None) -> None:
        """Put the gripper and cubes (upright, at rest) at a raw state; the actuator targets
        hold that gripper pose and finger opening."""
        data = self.data if data is None else data
        raw = np.asarray(raw, np.float64)
        mujoco.mj_resetData(self.model, data)
        data.qpos[self._grip_qpos] = raw[:3] - SLAB_CENTER
        data.qpos[self._finger_qpos] = raw[3:5]
        for i, adr in enumerate(self._block_qpos):
            data.qpos[adr : adr + 3] = raw[5 + 3 * i : 8 + 3 * i]
            data.qpos[adr + 3 : adr + 7] = (1.0, 0.0, 0.0, 0.0)
        data.ctrl[:3] = raw[:3] - SLAB_CENTER
        data.ctrl[3:5] = raw[3:5]
        mujoco.mj_forward(self.model, data)

    def block_speed(self) -> float:
        """The largest linear or angular speed of any cube (m/s or rad/s)."""
        return float(max(np.abs(self.data.qvel[a : a + 6]).max() for a in self._block_qvel))

    def physics_steps(self, n: int) -> None:
        """Advance ``n`` physics steps (2 ms each) with the current actuator targets."""
        mujoco.mj_step(self.model, self.data, nstep=n)

    def apply(self, action: np.ndarray) -> None:
        """One agent step: gripper target from ``action`` (4,) in [-1, 1], 20 physics steps."""
        action = np.clip(action, -1.0, 1.0)
        grip = SLAB_CENTER + self.data.qpos[self._grip_qpos]
        target = np.clip(grip + ACTION_SCALE * action[:3], SLAB_LOW, SLAB_HIGH)
        self.data.ctrl[:3] = target - SLAB_CENTER
        self.data.ctrl[3:5] = (action[3] + 1.0) / 2.0 * FINGER_OPEN
        self.physics_steps(FRAME_SKIP)


def start_state() -> np.ndarray:
    """The raw start state: gripper open at (1.33, 0.75, 0.55), cubes on the table."""
    blocks = [(BLOCK_X, y, TABLE_TOP + BLOCK_HALF) for y in BLOCK_START_Y]
    return np.concatenate([GRIPPER_START, [FINGER_OPEN] * 2, np.ravel(blocks)])


class Stack3Env(GoalEnv):
    """The ``stack3`` goal environment, or ``stack3-pixel`` with ``pixel=True``.

    Observations ``{"state", "goal"}`` (14-d normalised) or ``{"image", "goal"}`` (64x64x3 uint8
    from the ``front`` camera; the goal image is the goal state rendered). ``info["state"]`` is
    the 14-d normalised state in both; the reward is 1.0 on success, else 0.0.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}  # noqa: RUF012 (gymnasium API)

    def __init__(
        self, pixel: bool = False, render_mode: str | None = None, render_size: int = IMAGE_SIZE
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unsupported render_mode {render_mode!r}; use None or 'rgb_array'")
        self.pixel = pixel
        self.render_mode = render_mode
        self.sim = Stack3Sim()
        self._goal_data = mujoco.MjData(self.sim.model)
        self._state_renderer = StateRenderer(self.sim.model, camera="front")
        self._renderer = OffscreenRenderer(self.sim.model, IMAGE_SIZE, camera="front")
        self._view_renderer = (
            self._renderer
            if render_size == IMAGE_SIZE
            else OffscreenRenderer(self.sim.model, render_size, camera="front")
        )
        self.obs_key = "image" if pixel else "state"
        self.episode_length = EPISODE_LENGTH
        self.goal_low = np.zeros(STATE_DIM, np.float32)
        self.goal_high = np.ones(STATE_DIM, np.float32)
        if pixel:
            view = spaces.Box(0, 255, (IMAGE_SIZE, IMAGE_SIZE, 3), np.uint8)
        else:
            view = spaces.Box(0.0, 1.0, (STATE_DIM,), np.float32)
        self.observation_space = spaces.Dict({self.obs_key: view, "goal": view})
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        self._goal = normalize(start_state())
        # Replaced at every reset; a blank image until then, so that constructing a pixel env
        # opens no GL context.
        self._goal_obs = view.low.copy() if pixel else self._goal.copy()
        self._steps = 0

    def eval_goals(self) -> np.ndarray:
        """The 15 goals (15, 14), normalised: 3 picks, 6 two-cube and 6 three-cube towers."""
        from peg.envs.stack3_goals import eval_goals

        return eval_goals()

    def goal_groups(self) -> dict[str, range]:
        """``pick`` (goals 0-2), ``towers2`` (3-8) and ``towers3`` (9-14, the paper's metric)."""
        from peg.envs.stack3_goals import GOAL_GROUPS

        return dict(GOAL_GROUPS)

    def success(self, state: np.ndarray, goal: np.ndarray) -> bool:
        """The grip point and every cube within 0.03 m of the goal's (judged in metres)."""
        return bool(goal_error(state, goal) < SUCCESS_DISTANCE)

    def goal_observation(self, goal: np.ndarray) -> np.ndarray:
        """The goal vector (float32) or, for the pixel variant, the goal state rendered."""
        goal = np.asarray(goal, dtype=np.float32)
        if not self.pixel:
            return goal.copy()
        self.sim.set_raw_state(denormalize(goal), self._goal_data)
        return self._renderer.render(self._goal_data)

    @property
    def state(self) -> np.ndarray:
        """The current normalised 14-d state (float32)."""
        return normalize(self.sim.raw_state())

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """The start state (no noise). ``options={"goal": state}`` sets the goal; otherwise a
        random evaluation goal."""
        super().reset(seed=seed)
        self.sim.set_raw_state(start_state())
        self._steps = 0
        return self.set_goal(self.reset_goal(options))

    def _advance(self, action: np.ndarray) -> None:
        self.sim.apply(action)

    def render(self) -> np.ndarray | None:
        """A ``render_size`` square front-camera frame (``render_mode="rgb_array"``)."""
        if self.render_mode != "rgb_array":
            return None
        return self._view_renderer.render(self.sim.data)

    def render_frame(self) -> np.ndarray:
        """The 64x64 front-camera frame whatever the render mode (benchmarks, figures)."""
        return self._renderer.render(self.sim.data)

    def render_state(
        self, state: np.ndarray, goal: np.ndarray | None = None, size: int = STATE_IMAGE_SIZE
    ) -> np.ndarray:
        """The normalised 14-d ``state`` (cubes upright, at rest) from the ``front`` camera, at
        most 256 px; the goal's cubes as translucent cubes of their colours, its grip point a
        yellow dot."""
        raw = denormalize(self.checked_state(state))
        markers = []
        if goal is not None:
            target = object_positions(denormalize(self.checked_state(goal)))
            markers.append(Marker("sphere", target[0], (0.008, 0, 0), GRIP_GOAL_RGBA))
            half = GOAL_SCALE * BLOCK_HALF
            for pos, color in zip(target[1:], BLOCK_COLORS, strict=True):
                rgba = (*map(float, color.split()[:3]), GOAL_ALPHA)
                markers.append(Marker("box", pos, (half, half, half), rgba))
        return self._state_renderer.render(
            lambda data: self.sim.set_raw_state(raw, data), size, markers
        )

    def close(self) -> None:
        self._renderer.close()
        self._view_renderer.close()
        self._state_renderer.close()

    def _observation(self, state: np.ndarray) -> dict[str, np.ndarray]:
        view = self.render_frame() if self.pixel else state.copy()
        return {self.obs_key: view, "goal": self._goal_obs.copy()}

"""NES Super Mario Bros, World 1-1, as a pixel goal environment (``mario``).

Built directly on ``gym_super_mario_bros.SuperMarioBrosEnv`` (the full game, so the emulator can
play on into World 1-2), not through ``gym.make``: gym 0.26's ``make`` wrappers expect the old
4-tuple step API. This class is the ``gymnasium.Env``; the NES env is an internal emulator
handle whose old-API ``step`` is called once per emulator frame.

Choices, all fixed here:

- **Actions.** The agent's actors are continuous (truncated normal in [-1, 1]), so the action space
  is ``Box(-1, 1, (7,))``, a one-hot-style continuous relaxation of the 7 ``SIMPLE_MOVEMENT``
  buttons sets: the discrete action is the argmax (ties: the lowest index).
- **Frame skip 4.** One agent step presses the button set for 4 emulator frames; the observation
  is the last of them (no max-pool: the NES does not flicker sprites in 1-1 in a way that matters,
  and the last frame keeps goal frames exact emulator frames). A death or the flag ends the skip
  early.
- **64x64.** The 240x256 screen is resized with PIL's ``BOX`` filter (area averaging).
- **Episodes** truncate after 150 agent steps and terminate when Mario loses a life or touches the
  flagpole.
- **State** (``info["state"]``, float32): ``(x_pos, y_pos, world, stage)`` from the emulator's info.
- **Goals.** The goal space is that state vector; the 11 evaluation goals are stored states
  (``peg/data/mario_goals.npz``, made by ``python -m peg.envs.mario_goals``). A goal vector maps to
  the stored 64x64 frame of the *nearest stored goal* (`goal_observation`): arbitrary states have no
  frame of their own, so a goal-space vector alone is snapped to one of the 11. Pickers that
  choose replay steps (``replay`` for LEXA, ``replay-search`` for pixel PEG) pass the step's stored
  frame with it (`set_goal`'s ``observation``), so their goals are real frames the agent saw.
- **Success.** ``info["success"]`` is the original's rule: pixel MSE < 0.01 (values in [0, 1])
  between the observation and the goal frame. ``info["success_state"]`` (and `success`) is the
  state rule: same world and stage and ``|x - goal_x| < 16`` pixels (one tile).

NumPy 2 fixes (no site-packages file is edited): nes-py 8.2.1's ``ROM`` reads header bytes as
``np.uint8`` scalars and multiplies them (``prg_rom_size * 2**10``), which NumPy 2 rejects with
``OverflowError: Python integer 1024 out of bounds for uint8``; `_patch_nes_py_rom` replaces
``ROM.header`` at import so header bytes come back as int64. gym-super-mario-bros 7.4.0 does the
same with RAM bytes (``ram[0x6d] * 0x100``: ``Python integer 256 out of bounds``); the subclass
`_SuperMarioBros` recomputes the three RAM-derived values that overflow (x, y, level) with Python
ints. Nothing else changes.
"""

from __future__ import annotations

from importlib import resources
from typing import Any

import nes_py._rom
import numpy as np
from gymnasium import spaces
from nes_py.wrappers.joypad_space import JoypadSpace
from PIL import Image

from peg.envs.base import STATE_IMAGE_SIZE, GoalEnv


def _patch_nes_py_rom() -> None:
    """Make nes-py's ROM header arithmetic NumPy-2 safe (header bytes as int64, not uint8)."""
    rom_cls = nes_py._rom.ROM
    if getattr(rom_cls, "_peg_numpy2_patch", False):
        return
    rom_cls.header = property(lambda self: self.raw_data[:16].astype(np.int64))
    rom_cls._peg_numpy2_patch = True


_patch_nes_py_rom()

from gym_super_mario_bros.actions import SIMPLE_MOVEMENT  # noqa: E402 (after the ROM patch)
from gym_super_mario_bros.smb_env import SuperMarioBrosEnv  # noqa: E402


class _SuperMarioBros(SuperMarioBrosEnv):
    """``SuperMarioBrosEnv`` with its uint8 RAM arithmetic done in Python ints (NumPy 2)."""

    @property
    def _level(self) -> int:
        return int(self.ram[0x075F]) * 4 + int(self.ram[0x075C])

    @property
    def _x_position(self) -> int:
        return int(self.ram[0x6D]) * 0x100 + int(self.ram[0x86])

    @property
    def _y_position(self) -> int:
        y_pixel = int(self._y_pixel)
        if self._y_viewport < 1:  # above the viewport (the score board area)
            return 255 + (255 - y_pixel)
        return 255 - y_pixel


FRAME_SKIP = 4
IMAGE_SIZE = 64
EPISODE_LENGTH = 150
NUM_ACTIONS = len(SIMPLE_MOVEMENT)  # 7
SUCCESS_MSE = 0.01
SUCCESS_X_PIXELS = 16.0
STATE_DIM = 4  # x_pos, y_pos, world, stage

# The NES controller byte of each SIMPLE_MOVEMENT entry.
ACTION_BYTES = tuple(
    sum(JoypadSpace._button_map[b] for b in buttons) if buttons != ["NOOP"] else 0
    for buttons in SIMPLE_MOVEMENT
)


def resize_frame(screen: np.ndarray, size: int = IMAGE_SIZE) -> np.ndarray:
    """A 240x256x3 NES screen as a size x size x 3 uint8 image (area averaging)."""
    return np.asarray(Image.fromarray(screen).resize((size, size), Image.Resampling.BOX))


def state_vector(info: dict[str, Any]) -> np.ndarray:
    """``(x_pos, y_pos, world, stage)`` float32 from the NES env's info dict."""
    return np.array([info["x_pos"], info["y_pos"], info["world"], info["stage"]], np.float32)


def discrete_action(action: np.ndarray) -> int:
    """The SIMPLE_MOVEMENT index of a continuous (7,) action: its argmax."""
    action = np.asarray(action, dtype=np.float64)
    if action.shape != (NUM_ACTIONS,):
        raise ValueError(f"action must have shape ({NUM_ACTIONS},), got {action.shape}")
    return int(np.argmax(action))


def pixel_mse(a: np.ndarray, b: np.ndarray) -> float:
    """Mean squared difference of two uint8 images with values scaled to [0, 1]."""
    d = a.astype(np.float64) / 255.0 - b.astype(np.float64) / 255.0
    return float(np.mean(d * d))


def load_goals() -> dict[str, np.ndarray]:
    """The stored goal data: ``states`` (11, 4), ``frames`` (11, 64, 64, 3) uint8, ``steps``
    (11,) agent step of each goal along ``actions`` (the scripted discrete action sequence)."""
    path = resources.files("peg") / "data" / "mario_goals.npz"
    with resources.as_file(path) as p, np.load(p) as data:
        return {k: data[k].copy() for k in data.files}


class MarioCore:
    """The emulator behind `MarioEnv`: reset and one agent step (4 frames) of discrete actions.
    Also used by `peg.envs.mario_goals` to script the goals."""

    def __init__(self) -> None:
        self.nes = _SuperMarioBros()
        self.frames = 0  # emulator frames since reset

    def reset(self) -> tuple[np.ndarray, dict[str, Any]]:
        self.nes.reset()
        self.frames = 0
        return self.nes.screen, self.nes._get_info()

    def step(self, action: int) -> tuple[np.ndarray, dict[str, Any], bool, bool]:
        """Press SIMPLE_MOVEMENT[action] for up to 4 frames; returns (screen, info, died, flag)."""
        byte = ACTION_BYTES[action]
        info = self.nes._get_info()
        died = flag = False
        for _ in range(FRAME_SKIP):
            life = info["life"]
            screen, _, done, info = self.nes.step(byte)
            self.frames += 1
            died = done or info["life"] < life
            flag = bool(info["flag_get"])
            if died or flag:
                break
        return screen, info, died, flag


class MarioEnv(GoalEnv):
    """Super Mario Bros World 1-1 with 64x64 pixel observations ``{"image", "goal"}``; see the
    module docstring for the action relaxation, frame skip, goals and both success rules. The
    reward is 1.0 on (pixel) success, else 0.0."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 15}  # noqa: RUF012 (gymnasium API)

    def __init__(
        self, render_mode: str | None = None, episode_length: int = EPISODE_LENGTH
    ) -> None:
        """``episode_length`` other than 150 is for tests only (the emulator runs at a few hundred
        frames per second on a shared CPU)."""
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unsupported render_mode {render_mode!r}; use None or 'rgb_array'")
        self.render_mode = render_mode
        self._core: MarioCore | None = None  # started on first use (0.7 s: the start screen)
        self.obs_key = "image"
        self.episode_length = int(episode_length)
        goals = load_goals()
        self._goal_states = goals["states"].astype(np.float32)
        self._goal_frames = goals["frames"]
        self.goal_low = np.array([0.0, 0.0, 1.0, 1.0], np.float32)
        self.goal_high = np.array([4096.0, 255.0, 8.0, 4.0], np.float32)
        view = spaces.Box(0, 255, (IMAGE_SIZE, IMAGE_SIZE, 3), np.uint8)
        self.observation_space = spaces.Dict({"image": view, "goal": view})
        self.action_space = spaces.Box(-1.0, 1.0, (NUM_ACTIONS,), np.float32)
        self._screen = np.zeros((240, 256, 3), np.uint8)
        self._state = self._goal_states[0].copy()
        self._frame = np.zeros((IMAGE_SIZE, IMAGE_SIZE, 3), np.uint8)
        self._goal = self._goal_states[0].copy()
        self._goal_obs = self._goal_frames[0].copy()
        self._steps = 0

    @property
    def core(self) -> MarioCore:
        """The emulator, started on first use (an env made only for its goal list, like the
        trainer's evaluation envs between evaluations, never starts one)."""
        if self._core is None:
            self._core = MarioCore()
        return self._core

    def eval_goals(self) -> np.ndarray:
        """The 11 stored goal states (11, 4), in order of progress."""
        return self._goal_states.copy()

    def nearest_goal(self, goal: np.ndarray) -> int:
        """Index of the stored goal nearest to a goal vector: same world/stage first, then x, y."""
        g = np.asarray(goal, np.float64)
        s = self._goal_states.astype(np.float64)
        level_mismatch = (np.round(s[:, 2:4]) != np.round(g[2:4])).any(axis=1)
        dist = 1e6 * level_mismatch + np.abs(s[:, 0] - g[0]) + 0.1 * np.abs(s[:, 1] - g[1])
        return int(np.argmin(dist))

    def success(self, state: np.ndarray, goal: np.ndarray) -> bool:
        """The state rule: same world and stage and ``|x - goal_x| < 16`` pixels."""
        state = np.asarray(state, np.float64)
        goal = np.asarray(goal, np.float64)
        same_level = bool((np.round(state[2:4]) == np.round(goal[2:4])).all())
        return same_level and abs(state[0] - goal[0]) < SUCCESS_X_PIXELS

    def goal_observation(self, goal: np.ndarray) -> np.ndarray:
        """The stored 64x64 frame of the nearest stored goal."""
        return self._goal_frames[self.nearest_goal(goal)].copy()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Restart World 1-1 (deterministic). ``options={"goal": g}`` sets the goal; otherwise a
        random evaluation goal is drawn."""
        super().reset(seed=seed)
        self._screen, info = self.core.reset()
        self._state = state_vector(info)
        self._frame = resize_frame(self._screen)
        self._steps = 0
        return self.set_goal(self.reset_goal(options))

    def set_goal(
        self, goal: np.ndarray, observation: np.ndarray | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Set the goal vector (clipped to the bounds) and its frame, without stepping."""
        self._goal = self.checked_goal(goal)
        self._goal_obs = self.goal_view(self._goal, observation)
        return self._observation(), self._info()

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Press the argmax button set for 4 frames; terminates on death or the flag."""
        a = discrete_action(action)
        self._screen, nes_info, died, flag = self.core.step(a)
        self._state = state_vector(nes_info)
        self._frame = resize_frame(self._screen)
        self._steps += 1
        info = self._info()
        info["died"], info["flag_get"] = died, flag
        reward = 1.0 if info["success"] else 0.0
        terminated = died or flag
        truncated = self._steps >= self.episode_length and not terminated
        return self._observation(), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The full 240x256 NES screen (``render_mode="rgb_array"``)."""
        if self.render_mode != "rgb_array":
            return None
        return self._screen.copy()

    def render_state(
        self, state: np.ndarray, goal: np.ndarray | None = None, size: int = STATE_IMAGE_SIZE
    ) -> np.ndarray:
        """Not available: a state (x, y, world, stage) does not determine a frame (enemies,
        blocks, the timer); figures show Mario's image observations instead."""
        raise NotImplementedError(
            f"mario cannot render a state vector (x, y, world, stage) such as "
            f"{np.asarray(state).tolist()}; use its image observations"
        )

    def close(self) -> None:
        """Free the emulator (again: a no-op)."""
        if self._core is not None and self._core.nes._env is not None:
            self._core.nes.close()

    def _observation(self) -> dict[str, np.ndarray]:
        return {"image": self._frame.copy(), "goal": self._goal_obs.copy()}

    def _info(self) -> dict[str, Any]:
        mse = pixel_mse(self._frame, self._goal_obs)
        return {
            "state": self._state.copy(),
            "success": mse < SUCCESS_MSE,
            "success_state": self.success(self._state, self._goal),
            "pixel_mse": mse,
        }

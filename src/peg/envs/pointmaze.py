"""Point Maze: a point moving by bounded displacements in a 10x10 walled maze.

Cells are unit squares centred on integer (x, y), x, y in 0..9, so the domain is
[-0.5, 9.5]^2. The cell of a position is ``floor(p + 0.5)`` per axis (clipped to 0..9 so the
upper domain edge 9.5 belongs to cell 9). A step moves along x first, then along y; a blocked cell
boundary stops the motion on that axis, so the point slides along walls. The wall layout is the
package data file ``peg/data/pointmaze_layout.txt``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from functools import cache
from importlib.resources import files
from typing import Any

import numpy as np
from gymnasium import spaces

from peg.envs.base import GoalEnv

MAZE_SIZE = 10
LOW = -0.5
HIGH = MAZE_SIZE - 0.5
MAX_ACTION = 0.95
EPISODE_LENGTH = 50
SUCCESS_DISTANCE = 0.15
# Distance kept from blocked walls. Well above float32 resolution on [-0.5, 9.5] (~1e-6), so the
# float32 state reported to agents never lies on the wrong side of a wall.
WALL_MARGIN = 1e-5
IMAGE_SIZE = 64
HUMAN_IMAGE_SIZE = 256

START_CELL = (0, 0)
EVAL_GOALS = np.array(
    [(9, 9), (9, 4), (9, 0), (6, 9), (6, 4), (6, 0), (3, 9), (3, 4), (3, 0), (0, 9), (0, 4)],
    dtype=np.float32,
)
EVAL_GOALS.flags.writeable = False

FLOOR_COLOR = np.array([235, 235, 225], dtype=np.uint8)
WALL_COLOR = np.array([40, 40, 60], dtype=np.uint8)
AGENT_COLOR = np.array([220, 30, 30], dtype=np.uint8)
GOAL_COLOR = np.array([30, 170, 60], dtype=np.uint8)
# Sizes in pixels at a 64 px image; scaled linearly with the image size.
WALL_HALF_WIDTH_PX = 0.75
AGENT_RADIUS_PX = 2.5


@dataclass(frozen=True)
class MazeLayout:
    """Blocked cell boundaries and marked cells of a maze.

    ``vwall[i, y]``: boundary at x = i - 0.5 in row y (between cells (i-1, y) and (i, y)) is
    blocked, shape (size+1, size). ``hwall[x, j]``: boundary at y = j - 0.5 in column x is
    blocked, shape (size, size+1). Outer boundaries (index 0 and size) are always blocked.
    """

    vwall: np.ndarray
    hwall: np.ndarray
    goal_cells: tuple[tuple[int, int], ...]
    start_cell: tuple[int, int]

    @property
    def size(self) -> int:
        return self.vwall.shape[1]


def parse_layout(text: str) -> MazeLayout:
    """Parse an ASCII maze (``+``/``---``/``|`` walls, ``G`` goals, ``S`` start; top row is the
    highest y)."""
    lines = [line.rstrip() for line in text.splitlines() if line.strip()]
    size = (len(lines) - 1) // 2
    width = 4 * size + 1
    if size < 1 or len(lines) != 2 * size + 1 or any(len(line) != width for line in lines):
        raise ValueError(f"malformed maze layout: expected {2 * size + 1} lines of {width} chars")
    vwall = np.zeros((size + 1, size), dtype=bool)
    hwall = np.zeros((size, size + 1), dtype=bool)
    goals: list[tuple[int, int]] = []
    starts: list[tuple[int, int]] = []
    for j in range(size + 1):
        line = lines[2 * (size - j)]
        for x in range(size):
            segment = line[4 * x + 1 : 4 * x + 4]
            if segment not in ("---", "   "):
                raise ValueError(f"malformed horizontal wall {segment!r} at x={x}, j={j}")
            hwall[x, j] = segment == "---"
    for y in range(size):
        line = lines[2 * (size - 1 - y) + 1]
        for i in range(size + 1):
            if line[4 * i] not in "| ":
                raise ValueError(f"malformed vertical wall {line[4 * i]!r} at i={i}, y={y}")
            vwall[i, y] = line[4 * i] == "|"
        for x in range(size):
            mark = line[4 * x + 1 : 4 * x + 4].strip()
            if mark == "G":
                goals.append((x, y))
            elif mark == "S":
                starts.append((x, y))
            elif mark:
                raise ValueError(f"unknown cell mark {mark!r} at ({x}, {y})")
    outer_closed = (
        vwall[0].all() and vwall[size].all() and hwall[:, 0].all() and hwall[:, size].all()
    )
    if not outer_closed:
        raise ValueError("maze layout must be closed by outer walls")
    if len(starts) != 1:
        raise ValueError(f"maze layout needs exactly one start cell, found {len(starts)}")
    return MazeLayout(vwall, hwall, tuple(sorted(goals)), starts[0])


def bfs_distances(layout: MazeLayout, start: tuple[int, int]) -> np.ndarray:
    """Steps between neighbouring open cells from ``start`` to every cell, shape (size, size)
    indexed [x, y]; -1 where unreachable."""
    n = layout.size
    dist = np.full((n, n), -1, dtype=np.int64)
    dist[start] = 0
    queue = deque([start])
    while queue:
        x, y = queue.popleft()
        neighbours = (
            (x + 1, y, layout.vwall[x + 1, y]),
            (x - 1, y, layout.vwall[x, y]),
            (x, y + 1, layout.hwall[x, y + 1]),
            (x, y - 1, layout.hwall[x, y]),
        )
        for nx, ny, blocked in neighbours:
            if not blocked and dist[nx, ny] < 0:
                dist[nx, ny] = dist[x, y] + 1
                queue.append((nx, ny))
    return dist


@cache
def load_layout() -> MazeLayout:
    """The Point Maze layout shipped with peg, checked against the paper's facts."""
    text = files("peg").joinpath("data/pointmaze_layout.txt").read_text()
    layout = parse_layout(text)
    dist = bfs_distances(layout, START_CELL)
    assert layout.size == MAZE_SIZE and layout.start_cell == START_CELL
    assert (dist >= 0).all(), "every Point Maze cell must be reachable"
    assert dist[9, 9] == 22, f"(9, 9) must be 22 cells from the start, got {dist[9, 9]}"
    return layout


def cell_of(pos: np.ndarray) -> np.ndarray:
    """Integer cell index of positions ``(..., 2)``: ``floor(p + 0.5)`` clipped to the maze."""
    pos = np.asarray(pos, dtype=np.float64)
    return np.clip(np.floor(pos + 0.5), 0, MAZE_SIZE - 1).astype(np.int64)


class PointMazeCore:
    """Vectorised Point Maze dynamics and rendering for N points at once."""

    def __init__(self, layout: MazeLayout | None = None) -> None:
        self.layout = layout if layout is not None else load_layout()
        self._backgrounds: dict[int, np.ndarray] = {}

    def step(self, pos: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Move points ``pos`` (N, 2) by displacements ``action`` (N, 2), clipped to
        [-0.95, 0.95], x first then y, stopping at walls. Returns new float64 positions (N, 2)."""
        pos = np.asarray(pos, dtype=np.float64)
        action = np.asarray(action, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 2 or action.shape != pos.shape:
            raise ValueError(
                f"expected pos and action of shape (N, 2), got {pos.shape}, {action.shape}"
            )
        if not np.isfinite(action).all():
            raise ValueError("actions must be finite")
        if not ((pos >= LOW) & (pos <= HIGH)).all():
            raise ValueError(f"positions must lie in [{LOW}, {HIGH}]")
        action = np.clip(action, -MAX_ACTION, MAX_ACTION)
        new = pos.copy()
        cell = cell_of(pos)
        walls = (self.layout.vwall, self.layout.hwall.T)  # [axis][i, other]: boundary at i - 0.5
        # Along each axis |a| < 1, so a move crosses at most one cell boundary.
        for axis in (0, 1):
            c, other = cell[:, axis], cell[:, 1 - axis]
            moved = new[:, axis] + action[:, axis]
            crossing = np.floor(moved + 0.5).astype(np.int64) - c  # -1, 0 or 1
            blocked = (crossing != 0) & walls[axis][c + (crossing > 0), other]
            stop = np.where(crossing > 0, c + 0.5 - WALL_MARGIN, c - 0.5 + WALL_MARGIN)
            new[:, axis] = np.where(blocked, stop, moved)
            cell[:, axis] = np.where(blocked, c, c + crossing)
        # Keep the margin from every blocked wall of the final cell: an x move can end next to
        # a wall of the row that the y move then enters.
        for axis in (0, 1):
            c, other = cell[:, axis], cell[:, 1 - axis]
            lo = np.where(walls[axis][c, other], c - 0.5 + WALL_MARGIN, -np.inf)
            hi = np.where(walls[axis][c + 1, other], c + 0.5 - WALL_MARGIN, np.inf)
            new[:, axis] = np.clip(new[:, axis], lo, hi)
        return new

    def background(self, size: int = IMAGE_SIZE) -> np.ndarray:
        """The floor-and-walls image (size, size, 3), cached per size (read-only)."""
        if size not in self._backgrounds:
            image = self._draw_background(size)
            image.flags.writeable = False
            self._backgrounds[size] = image
        return self._backgrounds[size]

    def _draw_background(self, size: int) -> np.ndarray:
        scale = size / MAZE_SIZE  # pixels per cell
        half_width = WALL_HALF_WIDTH_PX * size / IMAGE_SIZE / scale  # in world units
        centres = (np.arange(size) + 0.5) / scale
        wx = centres[None, :] + LOW  # world x of each column, y of each row (top = 9.5)
        wy = HIGH - centres[:, None]
        # Nearest boundary index along each axis and the cell along the other one.
        bx = np.clip(np.rint(wx + 0.5).astype(np.int64), 0, MAZE_SIZE)
        by = np.clip(np.rint(wy + 0.5).astype(np.int64), 0, MAZE_SIZE)
        cx, cy = cell_of(wx), cell_of(wy)
        # Walls are extended by their half width at both ends so corners are filled.
        cx_lo = cell_of(wx - half_width)
        cx_hi = cell_of(wx + half_width)
        cy_lo = cell_of(wy - half_width)
        cy_hi = cell_of(wy + half_width)
        near_v = np.abs(wx - (bx - 0.5)) < half_width
        near_h = np.abs(wy - (by - 0.5)) < half_width
        vwall, hwall = self.layout.vwall, self.layout.hwall
        on_v = near_v & (vwall[bx, cy] | vwall[bx, cy_lo] | vwall[bx, cy_hi])
        on_h = near_h & (hwall[cx, by] | hwall[cx_lo, by] | hwall[cx_hi, by])
        image = np.broadcast_to(FLOOR_COLOR, (size, size, 3)).copy()
        image[on_v | on_h] = WALL_COLOR
        return image

    def render(self, pos: np.ndarray, size: int = IMAGE_SIZE) -> np.ndarray:
        """Top-down images (N, size, size, 3) uint8 of the agent (a disc) at each position."""
        pos = np.asarray(pos, dtype=np.float64)
        images = np.broadcast_to(self.background(size), (len(pos), size, size, 3)).copy()
        images[disc_pixels(pos, size, AGENT_RADIUS_PX * size / IMAGE_SIZE)] = AGENT_COLOR
        return images

    def render_human(
        self, pos: np.ndarray, goal: np.ndarray | None = None, size: int = HUMAN_IMAGE_SIZE
    ) -> np.ndarray:
        """A single larger image (size, size, 3) of the agent at ``pos`` (2,) and a goal marker."""
        image = self.background(size).copy()
        radius = AGENT_RADIUS_PX * size / IMAGE_SIZE
        if goal is not None:
            image[disc_pixels(np.reshape(goal, (1, 2)), size, radius)[1:]] = GOAL_COLOR
        image[disc_pixels(np.reshape(pos, (1, 2)), size, radius)[1:]] = AGENT_COLOR
        return image


def disc_pixels(
    pos: np.ndarray, size: int, radius: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Indices (image, row, column) of the pixels whose centres lie within ``radius`` pixels of
    each position (N, 2), clipped to the image."""
    u, v = pixel_coordinates(np.asarray(pos, dtype=np.float64), size)
    # Only a small window around each centre can be inside the disc.
    offsets = np.arange(-int(np.ceil(radius)) - 1, int(np.ceil(radius)) + 2)
    cols = np.floor(u).astype(np.int64)[:, None] + offsets
    rows = np.floor(v).astype(np.int64)[:, None] + offsets
    du = (cols + 0.5 - u[:, None]) ** 2
    dv = (rows + 0.5 - v[:, None]) ** 2
    inside = dv[:, :, None] + du[:, None, :] <= radius**2
    inside &= ((rows >= 0) & (rows < size))[:, :, None] & ((cols >= 0) & (cols < size))[:, None, :]
    n, i, j = np.nonzero(inside)
    return n, rows[n, i], cols[n, j]


def pixel_coordinates(pos: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Continuous image coordinates (column u, row v) of positions (N, 2); y = 9.5 is the top."""
    scale = size / MAZE_SIZE
    return (pos[:, 0] - LOW) * scale, (HIGH - pos[:, 1]) * scale


class PointMazeEnv(GoalEnv):
    """The Point Maze goal environment (``pointmaze`` or, with ``pixel=True``,
    ``pointmaze-pixel``).

    Observations: ``{"state": (x, y), "goal": (x, y)}`` float32, or 64x64x3 uint8 top-down images
    ``{"image", "goal"}`` where the goal image shows the agent at the goal. Actions are 2-d
    displacements in [-0.95, 0.95]. Episodes truncate after 50 steps and never terminate; the
    reward is 1.0 on success (L2 distance to the goal < 0.15), else 0.0.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012 (gymnasium API)

    def __init__(self, pixel: bool = False, render_mode: str | None = None) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unsupported render_mode {render_mode!r}; use None or 'rgb_array'")
        self.pixel = pixel
        self.render_mode = render_mode
        self.core = PointMazeCore()
        self.obs_key = "image" if pixel else "state"
        self.episode_length = EPISODE_LENGTH
        self.goal_low = np.full(2, LOW, dtype=np.float32)
        self.goal_high = np.full(2, HIGH, dtype=np.float32)
        if pixel:
            view = spaces.Box(0, 255, (IMAGE_SIZE, IMAGE_SIZE, 3), np.uint8)
        else:
            view = spaces.Box(LOW, HIGH, (2,), np.float32)
        self.observation_space = spaces.Dict({self.obs_key: view, "goal": view})
        self.action_space = spaces.Box(-MAX_ACTION, MAX_ACTION, (2,), np.float32)
        self._pos = np.zeros(2)
        self._goal = EVAL_GOALS[0].copy()
        self._goal_obs = self.goal_observation(self._goal)
        self._steps = 0

    def eval_goals(self) -> np.ndarray:
        """The 11 evaluation goals (11, 2) in the paper's order."""
        return EVAL_GOALS.copy()

    def success(self, state: np.ndarray, goal: np.ndarray) -> bool:
        """L2 distance between ``state`` and ``goal`` below 0.15."""
        diff = np.asarray(state, np.float64)[:2] - np.asarray(goal, np.float64)[:2]
        return bool(np.linalg.norm(diff) < SUCCESS_DISTANCE)

    @staticmethod
    def success_cell(state: np.ndarray, goal: np.ndarray) -> bool:
        """The lenient success: ``state`` is in the goal's cell."""
        return bool((cell_of(state) == cell_of(goal)).all())

    def goal_observation(self, goal: np.ndarray) -> np.ndarray:
        """The goal vector (float32) or, for the pixel variant, the agent rendered at it."""
        goal = np.asarray(goal, dtype=np.float32)
        if self.pixel:
            return self.core.render(goal[None])[0]
        return goal.copy()

    @property
    def state(self) -> np.ndarray:
        """The agent's current position as float32 (2,)."""
        return self._pos.astype(np.float32)

    @property
    def goal(self) -> np.ndarray:
        """The current episode's goal as float32 (2,)."""
        return self._goal.copy()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start in a uniform position inside cell (0, 0). ``options={"goal": (x, y)}`` sets the
        goal (clipped to the domain); otherwise a random evaluation goal is drawn."""
        super().reset(seed=seed)
        # The start is drawn first so that it does not depend on whether a goal is given.
        half = 0.5 - WALL_MARGIN
        self._pos = np.asarray(START_CELL, np.float64) + self.np_random.uniform(-half, half, 2)
        self._steps = 0
        return self.set_goal(self.reset_goal(options))

    def _advance(self, action: np.ndarray) -> None:
        """Move by ``action`` (clipped to [-0.95, 0.95]), stopping at walls."""
        self._pos = self.core.step(self._pos[None], action[None])[0]

    def render(self) -> np.ndarray | None:
        """A 256x256 image of the maze, the agent and the goal (``render_mode="rgb_array"``)."""
        if self.render_mode != "rgb_array":
            return None
        return self.core.render_human(self.state, self._goal)

    def render_state(
        self, state: np.ndarray, goal: np.ndarray | None = None, size: int = HUMAN_IMAGE_SIZE
    ) -> np.ndarray:
        """The maze with the agent (red) at ``state`` and the goal (green) at ``goal``."""
        pos = self.checked_state(state)
        marker = None if goal is None else self.checked_state(goal)
        return self.core.render_human(pos, marker, int(size))

    def position_map(self, size: int = HUMAN_IMAGE_SIZE) -> tuple[np.ndarray, tuple] | None:
        """The floor and walls, extent the whole domain [-0.5, 9.5]^2."""
        return self.core.background(int(size)), (LOW, HIGH, LOW, HIGH)

    def _observation(self, state: np.ndarray) -> dict[str, np.ndarray]:
        # Images are rendered from the reported float32 state so both views agree exactly.
        view = self.core.render(state[None])[0] if self.pixel else state.copy()
        return {self.obs_key: view, "goal": self._goal_obs.copy()}

    def _info(self, state: np.ndarray) -> dict[str, Any]:
        return {
            "state": state,
            "success": self.success(state, self._goal),
            "success_cell": self.success_cell(state, self._goal),
        }

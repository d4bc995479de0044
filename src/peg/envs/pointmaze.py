"""Point Maze: a point moving by bounded displacements in a 10x10 walled maze.

Cells are unit squares centred on integer (x, y), x, y in 0..9, so the domain is
[-0.5, 9.5]^2. The cell of a position is ``floor(p + 0.5)`` per axis (clipped to 0..9 so the
upper domain edge 9.5 belongs to cell 9). The wall layout is the package data file
``peg/data/pointmaze_layout.txt``.

Motion is the original's (``Maze.move`` of the Sibling Rivalry toy maze that PEG uses): a step
moves along the straight segment p -> p + d; at the first wall that the segment crosses it stops,
short of the wall by a repulsion uniform in [0, 0.01) on the blocked axis, and goes on with the
rest of the displacement's component parallel to that wall (which may stop at a second wall).
So no step crosses a wall, not even next to a corner. The start is uniform in cell (0, 0),
redrawn until it is at least 0.05 from the cell's walls on the sides it lies towards; an
evaluation episode's goal is drawn the same way in its goal's cell with 0.175
(`PointMazeEnv.eval_goal`). Actions in [-1, 1] map linearly onto displacements in [-0.95, 0.95]
(the original's ``NormalizeAction``).

Deliberate differences from the original, none of them visible in practice:

- Which row or column a crossing is checked in is decided exactly. The original looks the cell up
  at 0.999 of the way to the crossing, so a segment passing within about 0.001 of a cell corner
  can cross a wall there or stop at one it passes beside (3 of 75,000 random and wall-hugging
  steps, docs/results/envs.md). A move exactly through a cell corner is checked on both sides of
  it here; the original checks only the start cell's walls there, passing between two walls that
  meet at the corner.
- No position ends closer than ``WALL_MARGIN`` = 1e-5 to a blocked wall of its cell (a repulsion
  below 1e-5, or a free move ending that close, is pushed back to it), so the float32 state
  reported to agents is never on or beyond a wall line. Since a stop leaves motion only along
  the wall, a step stops at most twice; the original's limit of 3 stops (after which it would
  stop on the wall line itself) never binds.
- Actions outside [-1, 1] are clipped to it (the original would move further); no policy or
  random prefill action lies there.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections import deque
from dataclasses import dataclass
from functools import cache
from importlib.resources import files
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces

from peg.envs.base import GoalEnv
from peg.errors import GoalError, PegError

MAX_ACTION = 0.95
EPISODE_LENGTH = 50
SUCCESS_DISTANCE = 0.15
REPULSION = 0.01
START_WALL_DISTANCE = 0.05
# The original's evaluation goals keep ``min_wall_dist=0.025 + dist_threshold`` from the walls.
GOAL_WALL_DISTANCE = 0.025 + SUCCESS_DISTANCE
# The lenient success: L2 distance below this to the goal cell's centre (reported only).
LENIENT_DISTANCE = 0.7
# Distance kept from blocked walls. Well above float32 resolution on [-0.5, 9.5] (~1e-6), so the
# float32 state reported to agents never lies on the wrong side of a wall.
WALL_MARGIN = 1e-5
# How far below the next cell's boundary a stop is kept so that ``floor(p + 0.5)`` is its cell
# (the float just below c + 0.5 is not enough: adding 0.5 rounds it up).
CELL_INSIDE = 1e-9
IMAGE_SIZE = 64
HUMAN_IMAGE_SIZE = 256
# Evaluation goals of a layout without ``G`` cells: this many of the cells farthest from the start.
FARTHEST_GOALS = 5

FLOOR_COLOR = np.array([235, 235, 225], dtype=np.uint8)
WALL_COLOR = np.array([40, 40, 60], dtype=np.uint8)
AGENT_COLOR = np.array([220, 30, 30], dtype=np.uint8)
GOAL_COLOR = np.array([30, 170, 60], dtype=np.uint8)
# Sizes in pixels at a 64 px image; scaled linearly with the image size.
WALL_HALF_WIDTH_PX = 0.75
AGENT_RADIUS_PX = 2.5


class LayoutError(PegError, ValueError):
    """A maze layout file that cannot be used (one line naming the fault)."""


@dataclass(frozen=True)
class MazeLayout:
    """Blocked cell boundaries and marked cells of a ``width`` x ``height`` maze.

    ``vwall[i, y]``: boundary at x = i - 0.5 in row y (between cells (i-1, y) and (i, y)) is
    blocked, shape (width+1, height). ``hwall[x, j]``: boundary at y = j - 0.5 in column x is
    blocked, shape (width, height+1). Outer boundaries are always blocked. ``goal_cells``: the
    evaluation goal cells in order (x descending, then y descending: the paper's order for the
    shipped maze), the ``G`` marks or, without any, the cells farthest from the start
    (``goals_marked`` False).
    """

    vwall: np.ndarray
    hwall: np.ndarray
    goal_cells: tuple[tuple[int, int], ...]
    start_cell: tuple[int, int]
    goals_marked: bool = True

    @property
    def width(self) -> int:
        return self.hwall.shape[0]

    @property
    def height(self) -> int:
        return self.vwall.shape[1]

    @property
    def low(self) -> np.ndarray:
        """The domain's lower corner (float32 (2,)): cell (0, 0)'s lower-left corner."""
        return np.full(2, -0.5, dtype=np.float32)

    @property
    def high(self) -> np.ndarray:
        """The domain's upper corner (float32 (2,)): (width - 0.5, height - 0.5)."""
        return np.array([self.width - 0.5, self.height - 0.5], dtype=np.float32)

    @property
    def view(self) -> tuple[float, float, float, float]:
        """World extent (x_min, x_max, y_min, y_max) of the square images: the domain, centred
        in a square of side max(width, height) (the shipped maze: exactly [-0.5, 9.5]^2)."""
        side = max(self.width, self.height)
        x0 = (self.width - side) / 2 - 0.5
        y0 = (self.height - side) / 2 - 0.5
        return x0, x0 + side, y0, y0 + side

    def eval_goals(self) -> np.ndarray:
        """The evaluation goal cells' centres, float32 (num_goals, 2)."""
        return np.array(self.goal_cells, dtype=np.float32).reshape(-1, 2)

    def cell_of(self, pos: np.ndarray) -> np.ndarray:
        """Integer cell index of positions ``(..., 2)``: ``floor(p + 0.5)`` clipped to the maze."""
        pos = np.asarray(pos, dtype=np.float64)
        top = np.array([self.width - 1, self.height - 1])
        return np.clip(np.floor(pos + 0.5), 0, top).astype(np.int64)

    @property
    def reachable(self) -> np.ndarray:
        """Bool (width, height): the cells reachable from the start cell."""
        return bfs_distances(self, self.start_cell) >= 0


def _goal_order(cells: list[tuple[int, int]]) -> tuple[tuple[int, int], ...]:
    return tuple(sorted(cells, key=lambda c: (-c[0], -c[1])))


def parse_layout(text: str, source: str = "maze layout") -> MazeLayout:
    """Parse an ASCII maze of any rectangular size (``+``/``---``/``|`` walls, ``G`` evaluation
    goals, ``S`` start; the top row is the highest y). Raises `LayoutError` naming the line of a
    ragged or malformed file, a missing start, or a ``G`` cell unreachable from ``S``; warns
    about free cells unreachable from ``S``."""
    numbered = [(n, line.rstrip()) for n, line in enumerate(text.splitlines(), 1) if line.strip()]
    if len(numbered) < 3 or len(numbered) % 2 == 0:
        raise LayoutError(
            f"{source}: expected an odd number (>= 3) of non-empty lines (2 per row + 1), "
            f"got {len(numbered)}"
        )
    first_no, first = numbered[0]
    for n, line in numbered:
        if len(line) != len(first):
            raise LayoutError(
                f"{source}: line {n} has {len(line)} characters, line {first_no} has "
                f"{len(first)} (ragged layout)"
            )
    if len(first) < 5 or (len(first) - 1) % 4:
        raise LayoutError(
            f"{source}: line {first_no} has {len(first)} characters, expected 4 per cell + 1"
        )
    width, height = (len(first) - 1) // 4, (len(numbered) - 1) // 2
    vwall = np.zeros((width + 1, height), dtype=bool)
    hwall = np.zeros((width, height + 1), dtype=bool)
    goals: list[tuple[int, int]] = []
    starts: list[tuple[int, int]] = []
    for j in range(height + 1):
        n, line = numbered[2 * (height - j)]
        for x in range(width):
            segment = line[4 * x + 1 : 4 * x + 4]
            if segment not in ("---", "   ") or line[4 * x] not in "+ ":
                raise LayoutError(
                    f"{source}: line {n}: malformed wall row {line[4 * x : 4 * x + 4]!r} at "
                    f"column {4 * x + 1} (expected '+---' or '+   ')"
                )
            hwall[x, j] = segment == "---"
    for y in range(height):
        n, line = numbered[2 * (height - 1 - y) + 1]
        for i in range(width + 1):
            if line[4 * i] not in "| ":
                raise LayoutError(
                    f"{source}: line {n}: malformed vertical wall {line[4 * i]!r} at column "
                    f"{4 * i + 1} (expected '|' or ' ')"
                )
            vwall[i, y] = line[4 * i] == "|"
        for x in range(width):
            mark = line[4 * x + 1 : 4 * x + 4].strip()
            if mark == "G":
                goals.append((x, y))
            elif mark == "S":
                starts.append((x, y))
            elif mark:
                raise LayoutError(
                    f"{source}: line {n}: unknown cell mark {mark!r} at column {4 * x + 2} "
                    "(valid: 'S', 'G' or blank)"
                )
    outer = vwall[0].all() and vwall[width].all() and hwall[:, 0].all() and hwall[:, height].all()
    if not outer:
        raise LayoutError(f"{source}: the maze must be closed by outer walls")
    if len(starts) != 1:
        raise LayoutError(f"{source}: needs exactly one start cell 'S', found {len(starts)}")
    layout = MazeLayout(vwall, hwall, (), starts[0])
    dist = bfs_distances(layout, starts[0])
    for x, y in goals:
        if dist[x, y] < 0:
            raise LayoutError(f"{source}: goal cell 'G' at ({x}, {y}) is unreachable from 'S'")
    unreachable = np.argwhere(dist < 0)
    if len(unreachable):
        cells = ", ".join(f"({x}, {y})" for x, y in unreachable[:5])
        more = f" and {len(unreachable) - 5} more" if len(unreachable) > 5 else ""
        warnings.warn(
            f"{source}: {len(unreachable)} cells are unreachable from 'S': {cells}{more}",
            stacklevel=2,
        )
    if goals:
        return dataclasses.replace(layout, goal_cells=_goal_order(goals))
    return dataclasses.replace(layout, goal_cells=farthest_cells(dist), goals_marked=False)


def farthest_cells(dist: np.ndarray, count: int = FARTHEST_GOALS) -> tuple[tuple[int, int], ...]:
    """The `count` reachable cells farthest from the start (BFS steps ``dist``, -1 unreachable),
    the start itself excluded, farthest first (ties in the evaluation-goal order)."""
    cells = [(int(x), int(y)) for x, y in np.argwhere(dist > 0)]
    cells.sort(key=lambda c: (-dist[c], -c[0], -c[1]))
    return tuple(cells[:count])


def bfs_distances(layout: MazeLayout, start: tuple[int, int]) -> np.ndarray:
    """Steps between neighbouring open cells from ``start`` to every cell, shape
    (width, height) indexed [x, y]; -1 where unreachable."""
    dist = np.full((layout.width, layout.height), -1, dtype=np.int64)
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
def load_layout(path: str | None = None) -> MazeLayout:
    """The layout in the file ``path`` (`LayoutError` when it cannot be read or used), or, for
    None, the Point Maze layout shipped with peg, checked against the paper's facts."""
    if path is not None:
        try:
            text = Path(path).read_text()
        except (OSError, UnicodeDecodeError) as e:
            raise LayoutError(f"cannot read maze layout {path!r} ({e})") from e
        return parse_layout(text, path)
    text = files("peg").joinpath("data/pointmaze_layout.txt").read_text()
    layout = parse_layout(text, "shipped layout")
    dist = bfs_distances(layout, layout.start_cell)
    assert (layout.width, layout.height, layout.start_cell) == (10, 10, (0, 0))
    assert (dist >= 0).all(), "every Point Maze cell must be reachable"
    assert dist[9, 9] == 22, f"(9, 9) must be 22 cells from the start, got {dist[9, 9]}"
    return layout


def cell_of(pos: np.ndarray) -> np.ndarray:
    """Cell index of positions ``(..., 2)`` in the shipped maze (`MazeLayout.cell_of`)."""
    return load_layout().cell_of(pos)


EVAL_GOALS = load_layout().eval_goals()
"""The shipped maze's 11 evaluation goal cells' centres in the paper's order (read-only)."""
EVAL_GOALS.flags.writeable = False


class Crossings(NamedTuple):
    """Where the straight moves p -> p + d of N points cross cell boundaries: at most one per axis,
    as every displacement is below 1. Arrays (N, 2), one column per axis."""

    cell: np.ndarray
    """The start cell (float)."""
    step: np.ndarray
    """-1, 0 or 1: the boundary crossed along the axis (0: none)."""
    line: np.ndarray
    """The coordinate of that boundary."""
    frac: np.ndarray
    """The fraction of the move at which it is crossed (inf: none)."""
    blocked: np.ndarray
    """Whether there is a wall where the move crosses it."""


class PointMazeCore:
    """Vectorised Point Maze dynamics and rendering for N points at once."""

    def __init__(self, layout: MazeLayout | None = None) -> None:
        self.layout = layout if layout is not None else load_layout()
        # One flat table of both axes' boundaries: entry [axis, i, k + 1] tells whether the
        # boundary at coordinate i - 0.5 along `axis` is blocked in cell k of the other axis,
        # k = -1..n (cells outside the maze: open; only looked up beyond an outer wall), n the
        # larger side of the maze.
        width, height = self.layout.width, self.layout.height
        n = max(width, height)
        table = np.zeros((2, n + 1, n + 2), dtype=bool)
        table[0, : width + 1, 1 : height + 1] = self.layout.vwall
        table[1, : height + 1, 1 : width + 1] = self.layout.hwall.T
        self._blocked_table = table.ravel()
        self._row = n + 2
        self._axis_offset = np.array([0.0, (n + 1) * (n + 2)]) + 1
        self._low, self._high = self.layout.low, self.layout.high
        self._backgrounds: dict[int, np.ndarray] = {}

    def _blocked(self, boundary: np.ndarray, other: np.ndarray) -> np.ndarray:
        """(N, 2): whether boundary index ``boundary[:, axis]`` (float) along each axis is
        blocked in cell ``other[:, axis]`` (float) of the other axis."""
        index = self._axis_offset + boundary * self._row + other
        return self._blocked_table[index.astype(np.intp)]

    def crossings(self, pos: np.ndarray, delta: np.ndarray) -> Crossings:
        """The cell boundaries that the straight moves from ``pos`` (N, 2) by ``delta`` (N, 2)
        (components below 1) cross, each checked for a wall in the cell row or column that the
        move is in just before it (the original's ``Maze.move`` looks that cell up at 0.999 of
        the way to the crossing; here it is exact, and a move through a corner is checked in
        both)."""
        cell = np.floor(pos + 0.5)
        step = np.floor(pos + delta + 0.5) - cell
        line = cell + 0.5 * step
        crosses = step != 0
        frac = np.divide(line - pos, delta, out=np.full_like(pos, np.inf), where=crosses)
        # The cell along the other axis just before each crossing: moved on if the other
        # axis' boundary was crossed earlier. A move exactly through a cell corner is checked
        # on both sides of it (a wall ending at the corner blocks it).
        boundary = cell + (step > 0)
        other_frac, other_cell, other_step = frac[:, ::-1], cell[:, ::-1], step[:, ::-1]
        before = self._blocked(boundary, other_cell + other_step * (other_frac < frac))
        beyond = self._blocked(boundary, other_cell + other_step) & (other_frac == frac)
        return Crossings(cell, step, line, frac, (before | beyond) & crosses)

    def step(self, pos: np.ndarray, delta: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Move points ``pos`` (N, 2) by displacements ``delta`` (N, 2, components in
        [-0.95, 0.95]) as the original's ``Maze.move``: along the straight segment to the first
        wall it crosses, stopping short of it by a repulsion uniform in [0, 0.01) (drawn from
        ``rng``, one draw per stop) on the blocked axis, then on with the rest of the component
        parallel to the wall. Returns new float64 positions (N, 2), never within `WALL_MARGIN`
        of a wall of their cell."""
        pos = np.asarray(pos, dtype=np.float64)
        delta = np.asarray(delta, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 2 or delta.shape != pos.shape:
            raise ValueError(
                f"expected pos and delta of shape (N, 2), got {pos.shape}, {delta.shape}"
            )
        if not (np.abs(delta) <= MAX_ACTION).all():  # also rejects NaN
            raise ValueError(f"displacements must be finite and within +-{MAX_ACTION}")
        if not ((pos >= self._low) & (pos < self._high)).all():
            raise ValueError(f"positions must lie in [{self._low}, {self._high})")
        new = pos + delta  # the free moves; the points that stop are moved on below
        moving = np.arange(len(pos))
        # A stop leaves motion only along the wall it stopped at, so a move stops at most twice
        # (the original's limit of 3 stops never binds).
        for _ in range(2):
            c = self.crossings(pos, delta)
            frac = np.where(c.blocked, c.frac, np.inf)
            # Ties (a move exactly into a corner) in the original's order: the y wall when
            # moving down, else the x wall.
            tie = frac[:, 0] == frac[:, 1]
            axis = np.where(tie, delta[:, 1] < 0, frac[:, 1] < frac[:, 0]).astype(np.intp)
            first = frac[np.arange(len(pos)), axis]
            hit = np.flatnonzero(first < np.inf)
            if not len(hit):
                break
            rows, a, r = np.arange(len(hit)), axis[hit], first[hit, None]
            stop = pos[hit] + r * delta[hit]
            repulsion = REPULSION * rng.random(len(hit))
            stop[rows, a] = c.line[hit, a] - np.sign(delta[hit, a]) * repulsion
            # Keep the stop in the cell the move is in at the crossing (float rounding of
            # p + r * d may not; a zero repulsion would leave it on the wall line).
            cell = c.cell[hit] + c.step[hit] * (c.frac[hit] < r)
            pos = np.clip(stop, cell - 0.5, cell + 0.5 - CELL_INSIDE)
            delta = (1 - r) * delta[hit]
            delta[rows, a] = 0.0
            moving = moving[hit]
            new[moving] = pos + delta
        return self._off_walls(new)

    def _off_walls(self, pos: np.ndarray) -> np.ndarray:
        """``pos`` kept at least `WALL_MARGIN` from the blocked walls of its cell."""
        cell = np.floor(pos + 0.5)
        other = cell[:, ::-1]
        lo = np.where(self._blocked(cell, other), cell - 0.5 + WALL_MARGIN, -np.inf)
        hi = np.where(self._blocked(cell + 1, other), cell + 0.5 - WALL_MARGIN, np.inf)
        return np.clip(pos, lo, hi)

    def sample_in_cell(
        self, cell: np.ndarray, wall_distance: float, rng: np.random.Generator
    ) -> np.ndarray:
        """A position (2,) uniform in ``cell``, redrawn until a move of ``wall_distance`` per axis
        towards the side it lies on crosses no wall: the test of the original's
        ``Maze.sample_start`` (0.05, the start) and ``Maze.sample_goal`` (0.175, evaluation
        goals). So it is at least that far from the cell's walls on those sides, except where the
        move leaves the cell through an open side first: beside a wall that ends at that side it
        may come closer, as in the original."""
        centre = np.asarray(cell, dtype=np.float64)
        while True:
            shift = rng.uniform(-0.5, 0.5, 2)
            pos = centre + shift
            probe = wall_distance * np.sign(shift)
            if not self.crossings(pos[None], probe[None]).blocked.any():
                return pos

    def background(self, size: int = IMAGE_SIZE) -> np.ndarray:
        """The floor-and-walls image (size, size, 3), cached per size (read-only)."""
        if size not in self._backgrounds:
            image = self._draw_background(size)
            image.flags.writeable = False
            self._backgrounds[size] = image
        return self._backgrounds[size]

    def _draw_background(self, size: int) -> np.ndarray:
        x_min, x_max, _, y_max = self.layout.view
        width, height = self.layout.width, self.layout.height
        scale = size / (x_max - x_min)  # pixels per cell
        half_width = WALL_HALF_WIDTH_PX * size / IMAGE_SIZE / scale  # in world units
        centres = (np.arange(size) + 0.5) / scale
        wx = centres[None, :] + x_min  # world x of each column, y of each row (top = y_max)
        wy = y_max - centres[:, None]

        def cell(coord: np.ndarray, n: int) -> np.ndarray:
            return np.clip(np.floor(coord + 0.5), 0, n - 1).astype(np.int64)

        # Nearest boundary index along each axis and the cell along the other one.
        bx = np.clip(np.rint(wx + 0.5).astype(np.int64), 0, width)
        by = np.clip(np.rint(wy + 0.5).astype(np.int64), 0, height)
        cx, cy = cell(wx, width), cell(wy, height)
        # Walls are extended by their half width at both ends so corners are filled.
        cx_lo = cell(wx - half_width, width)
        cx_hi = cell(wx + half_width, width)
        cy_lo = cell(wy - half_width, height)
        cy_hi = cell(wy + half_width, height)
        near_v = np.abs(wx - (bx - 0.5)) < half_width
        near_h = np.abs(wy - (by - 0.5)) < half_width
        vwall, hwall = self.layout.vwall, self.layout.hwall
        on_v = near_v & (vwall[bx, cy] | vwall[bx, cy_lo] | vwall[bx, cy_hi])
        on_h = near_h & (hwall[cx, by] | hwall[cx_lo, by] | hwall[cx_hi, by])
        # A maze that is not square is centred in the image; the margin is drawn as wall.
        low, high = self.layout.low - half_width, self.layout.high + half_width
        outside = (wx < low[0]) | (wx > high[0]) | (wy < low[1]) | (wy > high[1])
        image = np.broadcast_to(FLOOR_COLOR, (size, size, 3)).copy()
        image[on_v | on_h | outside] = WALL_COLOR
        return image

    def render(self, pos: np.ndarray, size: int = IMAGE_SIZE) -> np.ndarray:
        """Top-down images (N, size, size, 3) uint8 of the agent (a disc) at each position."""
        pos = np.asarray(pos, dtype=np.float64)
        images = np.broadcast_to(self.background(size), (len(pos), size, size, 3)).copy()
        radius = AGENT_RADIUS_PX * size / IMAGE_SIZE
        images[disc_pixels(pos, size, radius, self.layout.view)] = AGENT_COLOR
        return images

    def render_human(
        self, pos: np.ndarray, goal: np.ndarray | None = None, size: int = HUMAN_IMAGE_SIZE
    ) -> np.ndarray:
        """A single larger image (size, size, 3) of the agent at ``pos`` (2,) and a goal marker."""
        image = self.background(size).copy()
        radius = AGENT_RADIUS_PX * size / IMAGE_SIZE
        view = self.layout.view
        if goal is not None:
            image[disc_pixels(np.reshape(goal, (1, 2)), size, radius, view)[1:]] = GOAL_COLOR
        image[disc_pixels(np.reshape(pos, (1, 2)), size, radius, view)[1:]] = AGENT_COLOR
        return image


def disc_pixels(
    pos: np.ndarray, size: int, radius: float, view: tuple[float, float, float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Indices (image, row, column) of the pixels whose centres lie within ``radius`` pixels of
    each position (N, 2) in an image of world extent ``view``, clipped to the image."""
    u, v = pixel_coordinates(np.asarray(pos, dtype=np.float64), size, view)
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


def pixel_coordinates(
    pos: np.ndarray, size: int, view: tuple[float, float, float, float] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Continuous image coordinates (column u, row v) of positions (N, 2) in an image of world
    extent ``view`` (`MazeLayout.view`; None: the shipped maze's, where y = 9.5 is the top)."""
    x_min, x_max, _, y_max = load_layout().view if view is None else view
    scale = size / (x_max - x_min)
    return (pos[:, 0] - x_min) * scale, (y_max - pos[:, 1]) * scale


class PointMazeEnv(GoalEnv):
    """The Point Maze goal environment (``pointmaze`` or, with ``pixel=True``,
    ``pointmaze-pixel``) on the shipped 10x10 layout or, with ``layout=FILE``, any layout file of
    the same ASCII format (`parse_layout`).

    Observations: ``{"state": (x, y), "goal": (x, y)}`` float32, or 64x64x3 uint8 top-down images
    ``{"image", "goal"}`` where the goal image shows the agent at the goal. Actions are 2-d
    displacements in [-0.95, 0.95]: an action in [-1, 1] times 0.95. Episodes truncate after 50
    steps and never terminate; the reward is 1.0 on success (L2 distance to the goal < 0.15),
    else 0.0. Goals must lie in the domain and in a cell reachable from the start (`GoalError`).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012 (gymnasium API)
    action_range = (-MAX_ACTION, MAX_ACTION)

    def __init__(
        self, pixel: bool = False, render_mode: str | None = None, layout: str | None = None
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unsupported render_mode {render_mode!r}; use None or 'rgb_array'")
        self.pixel = pixel
        self.render_mode = render_mode
        self.layout = load_layout(layout)
        self.core = PointMazeCore(self.layout)
        self._reachable = self.layout.reachable
        self._eval_goals = self.layout.eval_goals()
        self.obs_key = "image" if pixel else "state"
        self.episode_length = EPISODE_LENGTH
        self.goal_low, self.goal_high = self.layout.low, self.layout.high
        if pixel:
            view = spaces.Box(0, 255, (IMAGE_SIZE, IMAGE_SIZE, 3), np.uint8)
        else:
            view = spaces.Box(self.goal_low, self.goal_high, (2,), np.float32)
        self.observation_space = spaces.Dict({self.obs_key: view, "goal": view})
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._pos = np.zeros(2)
        self._goal = self._eval_goals[0].copy()
        self._goal_obs = self.goal_observation(self._goal)
        self._steps = None  # no episode before the first reset

    def eval_goals(self) -> np.ndarray:
        """The evaluation goal cells' centres (num_goals, 2): the shipped maze's 11 in the
        paper's order; a layout file's ``G`` cells, or its cells farthest from the start."""
        return self._eval_goals.copy()

    def eval_goal(self, index: int, rng: np.random.Generator) -> np.ndarray:
        """As the original's test-mode reset, a fresh draw per episode: uniform in the cell of
        evaluation goal ``index``, redrawn until a move of 0.175 (0.025 + the success distance)
        per axis towards the sides it lies on crosses no wall (`PointMazeCore.sample_in_cell`)."""
        pos = self.core.sample_in_cell(self._eval_goals[index], GOAL_WALL_DISTANCE, rng)
        return pos.astype(np.float32)

    def success(self, state: np.ndarray, goal: np.ndarray) -> bool:
        """L2 distance between ``state`` and ``goal`` below 0.15."""
        diff = np.asarray(state, np.float64)[:2] - np.asarray(goal, np.float64)[:2]
        return bool(np.linalg.norm(diff) < SUCCESS_DISTANCE)

    def success_cell(self, state: np.ndarray, goal: np.ndarray) -> bool:
        """The original's lenient success (``metric_success_cell``, reported only): ``state``
        within L2 distance 0.7 of the centre of ``goal``'s cell (so also from a neighbouring
        cell, and not from every corner of its own)."""
        centre = self.layout.cell_of(np.asarray(goal)[:2])
        diff = np.asarray(state, np.float64)[:2] - centre
        return bool(np.linalg.norm(diff) < LENIENT_DISTANCE)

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
        """Start in a uniform position inside the start cell ((0, 0) in the shipped maze), at
        least 0.05 from its walls (`PointMazeCore.sample_in_cell`). ``options={"goal": (x, y)}``
        sets the goal (`checked_goal`); otherwise a random evaluation goal's cell centre."""
        super().reset(seed=seed)
        # The start is drawn first so that it does not depend on whether a goal is given.
        self._pos = self.core.sample_in_cell(
            self.core.layout.start_cell, START_WALL_DISTANCE, self.np_random
        )
        self._steps = 0
        return self.set_goal(self.reset_goal(options))

    def _advance(self, action: np.ndarray) -> None:
        """Move by the displacement ``action`` (in [-0.95, 0.95]), stopping at walls; the
        repulsions come from the env's seeded generator."""
        self._pos = self.core.step(self._pos[None], action[None], self.np_random)[0]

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
        """The floor and walls, extent `MazeLayout.view` (the shipped maze: [-0.5, 9.5]^2)."""
        return self.core.background(int(size)), self.layout.view

    def checked_goal(self, goal: np.ndarray) -> np.ndarray:
        """`GoalEnv.checked_goal`, and the goal's cell must be reachable from the start (every
        cell of the shipped maze is)."""
        goal = super().checked_goal(goal)
        x, y = self.layout.cell_of(goal)
        if not self._reachable[x, y]:
            raise GoalError(
                f"goal {goal.tolist()} is in cell ({x}, {y}), which is unreachable from the "
                f"start cell {self.layout.start_cell}"
            )
        return goal

    def feasible_goal(self, goal: np.ndarray) -> np.ndarray:
        """A picked goal (inside the goal bounds) moved to the centre of the nearest reachable
        cell when its own cell is unreachable; unchanged otherwise (always, in the shipped
        maze)."""
        goal = np.asarray(goal, dtype=np.float32)
        x, y = self.layout.cell_of(goal)
        if self._reachable[x, y]:
            return goal
        cells = np.argwhere(self._reachable)
        nearest = cells[np.argmin(np.linalg.norm(cells - goal, axis=1))]
        return nearest.astype(np.float32)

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

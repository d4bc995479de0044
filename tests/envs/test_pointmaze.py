"""Tests of the Point Maze dynamics, rendering and gymnasium environment."""

from __future__ import annotations

import warnings
from collections import deque
from importlib.resources import files

import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from peg.envs.pointmaze import (
    AGENT_COLOR,
    EVAL_GOALS,
    GOAL_COLOR,
    REPULSION,
    WALL_COLOR,
    WALL_MARGIN,
    PointMazeCore,
    PointMazeEnv,
    bfs_distances,
    load_layout,
    parse_layout,
    pixel_coordinates,
)
from peg.envs.registry import make_env
from peg.errors import GoalError

LAYOUT = load_layout()
CORE = PointMazeCore()
LAYOUT_TEXT = files("peg").joinpath("data/pointmaze_layout.txt").read_text()


def cells(pos: np.ndarray) -> np.ndarray:
    return np.clip(np.floor(pos + 0.5), 0, 9).astype(int)


# The blocked walls as segments (W, 2 ends, 2 coords), read from the layout arrays.
WALLS = np.array(
    [((i - 0.5, y - 0.5), (i - 0.5, y + 0.5)) for i, y in np.argwhere(LAYOUT.vwall)]
    + [((x - 0.5, j - 0.5), (x + 0.5, j - 0.5)) for x, j in np.argwhere(LAYOUT.hwall)]
)


def orientation(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Sign of the turn a -> b -> c (broadcast over leading axes; 0: collinear)."""
    ab, ac = b - a, c - a
    return np.sign(ab[..., 0] * ac[..., 1] - ab[..., 1] * ac[..., 0])


def crossed_walls(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(N, W): whether segment p[n] -> q[n] properly crosses blocked wall w (each strictly
    separates the other's ends)."""
    a, b = p[:, None].astype(np.float64), q[:, None].astype(np.float64)
    c, d = WALLS[None, :, 0], WALLS[None, :, 1]
    return (orientation(a, b, c) * orientation(a, b, d) < 0) & (
        orientation(c, d, a) * orientation(c, d, b) < 0
    )


def wall_distance(pos: np.ndarray) -> np.ndarray:
    """Distance of each point (N, 2) to the nearest blocked wall beside it (a wall whose extent
    along the wall, half-open as cells are, contains the point's coordinate there)."""
    lo, hi = WALLS.min(axis=1)[None], WALLS.max(axis=1)[None]  # (1, W, 2)
    vertical = (lo[..., 0] == hi[..., 0])[..., None]
    along = np.where(vertical, [0, 1], [1, 0])  # (1, W, 2): 1 on the axis the wall runs along
    p = pos[:, None]
    beside = ((p >= lo) & (p < hi) | (along == 0)).all(-1)
    dist = (np.abs(p - lo) * (1 - along)).sum(-1)
    return np.where(beside, dist, np.inf).min(axis=1)


def clear_of_walls(p: np.ndarray, q: np.ndarray, gap: float) -> np.ndarray:
    """Whether the box spanned by p -> q, widened by ``gap``, touches no blocked wall."""
    lo, hi = np.minimum(p, q)[:, None] - gap, np.maximum(p, q)[:, None] + gap
    wall_lo, wall_hi = WALLS.min(axis=1)[None], WALLS.max(axis=1)[None]
    return ~((wall_lo <= hi) & (wall_hi >= lo)).all(-1).any(-1)


def assert_legal_step(old: np.ndarray, delta: np.ndarray, new: np.ndarray) -> None:
    """No wall crossed on the straight path old -> new, the domain kept, no wall closer than the
    margin; each axis moved by its full component (up to the margin) or stopped just short (less
    than the 0.01 repulsion) of a wall line that is blocked in a cell the step passed through."""
    assert np.isfinite(new).all() and ((new > -0.5) & (new < 9.5)).all()
    crossed = crossed_walls(old, new).any(axis=1)
    assert not crossed.any(), f"crossed a wall: {old[crossed][:3]} -> {new[crossed][:3]}"
    assert (wall_distance(new) >= WALL_MARGIN * (1 - 1e-9)).all()
    # Full moves, up to a push off a wall to the margin (e.g. running exactly along a wall line).
    full = np.abs(new - (old + delta)) <= WALL_MARGIN * (1 + 1e-9)
    for axis in (0, 1):
        stopped = ~full[:, axis]
        o, n, d = old[stopped], new[stopped], delta[stopped]
        direction = np.sign(d[:, axis])
        # (Pushing on from just short of a wall draws a new repulsion: it may move back.)
        assert (direction != 0).all() and ((n[:, axis] - o[:, axis]) * direction > -REPULSION).all()
        # The stop is just short of the boundary line the move was heading to.
        line = np.floor(n[:, axis] + 0.5) + 0.5 * direction
        gap = (line - n[:, axis]) * direction
        assert ((gap > 0) & (gap < REPULSION)).all()
        # That line is blocked somewhere along the cells the step spanned on the other axis
        # (up to its target there: a move exactly into a corner stops at a wall beyond it).
        walls = (LAYOUT.vwall, LAYOUT.hwall.T)[axis]
        boundary = (line + 0.5).astype(int)
        other = np.stack([o[:, 1 - axis], n[:, 1 - axis], o[:, 1 - axis] + d[:, 1 - axis]])
        first, last = cells(other.min(axis=0)), cells(other.max(axis=0))
        for b, lo, hi in zip(boundary, first, last, strict=True):
            assert walls[b, lo : hi + 1].any(), "stopped where no wall is"


def rollout(pos: np.ndarray, deltas: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Step ``pos`` (N, 2) through displacements ``deltas`` (T, N, 2), checking every step. A
    first zero move only puts points closer than the margin to a wall at the margin."""
    start = CORE.step(pos, np.zeros_like(pos), rng)
    assert (np.abs(start - pos) <= WALL_MARGIN * (1 + 1e-9)).all()
    pos = start
    for delta in deltas:
        new = CORE.step(pos, delta, rng)
        assert_legal_step(pos, delta, new)
        pos = new
    return pos


# Positions on and next to cell boundaries and corners, and axis-aligned or diagonal pushes.
boundaries = [k - 0.5 for k in range(11)]
special_coords = sorted(
    {b + d for b in boundaries for d in (0.0, 1e-6, -1e-6, 0.003, -0.003, WALL_MARGIN)}
    | set(range(10))
)
coordinate = st.one_of(
    st.floats(-0.5, 9.5, exclude_max=True),
    st.sampled_from([c for c in special_coords if -0.5 <= c < 9.5]),
)
delta_component = st.one_of(
    st.floats(-0.95, 0.95),
    st.sampled_from([0.0, 0.95, -0.95, 0.5, -0.5, 0.45, 1e-6, -1e-6, 0.0031, -0.0031]),
)


@settings(max_examples=150, deadline=None)
@given(
    pos=arrays(np.float64, st.tuples(st.integers(1, 8), st.just(2)), elements=coordinate),
    seed=st.integers(0, 2**32 - 1),
    data=st.data(),
)
def test_random_moves_never_cross_walls(pos: np.ndarray, seed: int, data: st.DataObject) -> None:
    steps = data.draw(st.integers(1, 15))
    deltas = data.draw(arrays(np.float64, (steps, len(pos), 2), elements=delta_component))
    rollout(pos, deltas, np.random.default_rng(seed))


push_deltas = [
    (sx * ax, sy * ay)
    for ax, ay in [(0.95, 0.0), (0.95, 0.95), (0.95, 1e-7), (0.95, 0.3), (0.05, 0.95), (0.6, 0.59)]
    for sx in (1, -1)
    for sy in (1, -1)
] + [(ay, ax) for ax, ay in [(0.95, 1e-7), (0.95, 0.3), (0.6, 0.59)]]


@settings(max_examples=150, deadline=None)
@given(
    cell=st.tuples(st.integers(0, 9), st.integers(0, 9)),
    offset=st.tuples(st.sampled_from([-0.5, -0.2, 0.0, 0.2, 0.5 - 1e-6, 0.5 - 0.004])),
    pushes=st.lists(st.tuples(st.sampled_from(push_deltas), st.integers(1, 4)), max_size=12),
)
def test_pushing_along_walls_and_into_corners(
    cell: tuple[int, int], offset: tuple[float], pushes: list[tuple[tuple[float, float], int]]
) -> None:
    pos = np.array([cell], dtype=np.float64) + offset[0]
    deltas = [d for d, repeat in pushes for _ in range(repeat)]
    if deltas:
        rollout(pos, np.array(deltas, dtype=np.float64)[:, None, :], np.random.default_rng(0))


def test_many_random_points_never_cross_walls() -> None:
    """Thousands of random and wall-hugging moves from all over the maze and from next to every
    cell corner."""
    rng = np.random.default_rng(0)
    corners = np.array([(i - 0.5, j - 0.5) for i in range(1, 10) for j in range(1, 10)])
    near_corners = np.repeat(corners, 8, axis=0) + rng.uniform(-0.02, 0.02, (648, 2))
    pos = np.concatenate([rng.uniform(-0.5, 9.5, (1400, 2)), near_corners])
    deltas = rng.uniform(-0.95, 0.95, size=(60, len(pos), 2))
    # Every other step pushes along an axis (runs along walls), every third diagonally.
    push = rng.random((60, len(pos), 1)) < [0.5, 0.5]
    deltas[::2] = 0.95 * np.sign(deltas[::2]) * push[::2]
    deltas[::3] = 0.95 * np.sign(deltas[::3]) * rng.uniform(0.5, 1.0, (20, len(pos), 1))
    rollout(pos, deltas, rng)


def test_move_clear_of_walls_is_taken_in_full() -> None:
    rng = np.random.default_rng(1)
    pos = rng.uniform(-0.5, 9.5, (20000, 2))
    delta = rng.uniform(-0.95, 0.95, (20000, 2))
    clear = clear_of_walls(pos, pos + delta, 0.02)
    assert clear.sum() > 1000
    new = CORE.step(pos[clear], delta[clear], rng)
    np.testing.assert_array_equal(new, pos[clear] + delta[clear])


def test_stop_at_a_wall_is_a_random_repulsion_below_001() -> None:
    """Straight into the blocked wall between cells (2, 0) and (3, 0) at x = 2.5: the point stops
    short of it by a repulsion spread over [0, 0.01) (at least the margin), y unchanged."""
    rng = np.random.default_rng(2)
    pos = np.stack([rng.uniform(1.6, 2.4, 5000), rng.uniform(-0.4, 0.4, 5000)], axis=1)
    new = CORE.step(pos, np.tile([0.95, 0.0], (5000, 1)), rng)
    gap = 2.5 - new[:, 0]
    assert ((gap >= WALL_MARGIN) & (gap < REPULSION)).all()
    assert gap.min() < 1e-4 and gap.max() > 0.0099 and abs(gap.mean() - 0.005) < 2e-4
    np.testing.assert_array_equal(new[:, 1], pos[:, 1])


def test_diagonal_into_a_wall_slides_with_the_parallel_component() -> None:
    cases = [
        # the wall at x = 2.5 blocks the x move; the top of (2, 0) is open: y goes on in full
        ((2.0, 0.0), (0.95, 0.6), (2.5, 0.6), 0),
        # the outer bottom wall blocks y; x in full
        ((0.0, 0.0), (0.3, -0.95), (0.3, -0.5), 1),
        # the top of (1, 0) blocks y at y = 0.5, after crossing x = 0.5 open: x in full
        ((0.2, 0.2), (0.9, 0.6), (1.1, 0.5), 1),
        # into the outer corner of (9, 9): y stops first, the slide along x stops at x = 9.5
        ((9.2, 9.1), (0.5, 0.9), (9.5, 9.5), None),
    ]
    for pos, delta, wall, axis in cases:
        new = CORE.step(np.array([pos]), np.array([delta]), np.random.default_rng(0))[0]
        gap = np.abs(np.array(wall) - new)
        stopped = [0, 1] if axis is None else [axis]
        assert ((gap[stopped] >= WALL_MARGIN) & (gap[stopped] < REPULSION)).all(), (pos, new)
        if axis is not None:
            np.testing.assert_allclose(new[1 - axis], wall[1 - axis], rtol=0, atol=1e-12)


def test_no_slip_past_a_wall_end() -> None:
    """A move that crosses x = 3.5 into column 4 and 3e-5 later y = 4.5, blocked above (4, 4): the
    original's look-up of the cell at 0.999 of the way lets this one through; here it stops."""
    pos, delta = np.array([[3.04901106, 4.04897782]]), np.array([[0.512162, 0.512162]])
    assert LAYOUT.hwall[4, 5] and not LAYOUT.hwall[3, 5] and not LAYOUT.vwall[4, 4]
    new = CORE.step(pos, delta, np.random.default_rng(0))
    assert_legal_step(pos, delta, new)
    assert new[0, 1] < 4.5
    np.testing.assert_allclose(new[0, 0], pos[0, 0] + delta[0, 0], rtol=0, atol=1e-12)


def test_no_slip_through_a_corner() -> None:
    """Moves exactly onto a cell corner where walls meet stop short of it: at (0.5, 0.5) the walls
    of (1, 1) meet and the start cell's sides are open (the original passes between them); at
    (1.5, 0.5) the top of (1, 0) and the left of (2, 1)."""
    assert LAYOUT.vwall[1, 1] and LAYOUT.hwall[1, 1]
    assert not LAYOUT.vwall[1, 0] and not LAYOUT.hwall[0, 1] and LAYOUT.vwall[2, 1]
    cases = [((0.0, 0.0), (0.5, 0.5)), ((0.2, 0.2), (0.5, 0.5)), ((1.0, 0.0), (1.5, 0.5))]
    for pos, corner in cases:
        start = np.array([pos])
        delta = np.array([corner]) - start
        new = CORE.step(start, delta, np.random.default_rng(0))
        assert (new < corner).all(), (pos, new)
        assert_legal_step(start, delta, new)


class FixedRandom:
    """A stand-in generator whose every draw is 0.37."""

    def random(self, size: int) -> np.ndarray:
        return np.full(size, 0.37)


def test_vectorised_core_equals_single_points() -> None:
    rng = np.random.default_rng(1)
    pos = rng.uniform(-0.5, 9.5, size=(64, 2))
    for _ in range(20):
        delta = rng.uniform(-0.95, 0.95, size=(64, 2))
        batched = CORE.step(pos, delta, FixedRandom())
        single = np.concatenate(
            [CORE.step(p[None], d[None], FixedRandom()) for p, d in zip(pos, delta, strict=True)]
        )
        np.testing.assert_array_equal(batched, single)
        images = CORE.render(batched)
        np.testing.assert_array_equal(images[[5, 40]], CORE.render(batched[[5, 40]]))
        pos = batched


def test_core_rejects_bad_input() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match=r"shape \(N, 2\), got \(3, 2\), \(2, 2\)"):
        CORE.step(np.zeros((3, 2)), np.zeros((2, 2)), rng)
    for pos in ([10.0, 0.0], [9.5, 0.0], [0.0, -0.6]):
        with pytest.raises(ValueError, match="positions must lie in"):
            CORE.step(np.array([pos]), np.zeros((1, 2)), rng)
    for delta in ([np.nan, 0.0], [0.96, 0.0], [0.0, -1.0]):
        with pytest.raises(ValueError, match="displacements must be finite and within"):
            CORE.step(np.zeros((1, 2)), np.array([delta]), rng)


def test_layout_walls_match_text() -> None:
    lines = LAYOUT_TEXT.splitlines()
    # bottom text row: "| S         | G     |     G         | G |"
    assert not LAYOUT.vwall[1, 0] and LAYOUT.vwall[3, 0] and LAYOUT.vwall[5, 0]
    assert lines[19][12] == "|" and lines[19][4] == " "
    # the boundary row above y = 0 is open at x = 0, 2 and blocked at x = 1
    assert not LAYOUT.hwall[0, 1] and LAYOUT.hwall[1, 1] and not LAYOUT.hwall[2, 1]
    assert LAYOUT.vwall[[0, 10]].all() and LAYOUT.hwall[:, [0, 10]].all()
    assert int(LAYOUT.vwall.sum()) == sum(line.count("|") for line in lines[1::2])
    assert int(LAYOUT.hwall.sum()) == sum(line.count("---") for line in lines[::2])


def test_parse_layout_rejects_malformed_text() -> None:
    with pytest.raises(ValueError, match="maze must be closed by outer walls"):
        parse_layout(LAYOUT_TEXT.replace("| S", "  S"))  # opens the outer wall
    with pytest.raises(ValueError, match="maze layout: the maze must be closed by outer walls"):
        parse_layout("\n".join(LAYOUT_TEXT.splitlines()[:-2]))
    with pytest.raises(ValueError, match="unknown cell mark 'X'"):
        parse_layout(LAYOUT_TEXT.replace(" S ", " X "))


def test_all_cells_reachable_and_far_corner_distance() -> None:
    dist = bfs_distances(LAYOUT, (0, 0))
    assert (dist >= 0).all()
    assert dist[9, 9] == 22


def test_dynamics_connectivity_matches_layout() -> None:
    """BFS over moves of the simulator itself (0.95 pushes from cell centres) gives the layout's
    distances."""
    centres = np.array([(x, y) for x in range(10) for y in range(10)], dtype=np.float64)
    neighbours: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for push in [(0.95, 0), (-0.95, 0), (0, 0.95), (0, -0.95)]:
        ends = cells(CORE.step(centres, np.tile(push, (100, 1)), np.random.default_rng(0)))
        for start, end in zip(centres.astype(int), ends, strict=True):
            if (end != start).any():
                neighbours.setdefault(tuple(start), []).append(tuple(end))
    dist = {(0, 0): 0}
    queue = deque([(0, 0)])
    while queue:
        c = queue.popleft()
        for n in neighbours.get(c, []):
            if n not in dist:
                dist[n] = dist[c] + 1
                queue.append(n)
    expected = bfs_distances(LAYOUT, (0, 0))
    assert len(dist) == 100
    assert all(expected[c] == d for c, d in dist.items())


def test_eval_goals_match_layout_marks_and_order() -> None:
    marks = {
        ((col - 2) // 4, 9 - (row - 1) // 2)
        for row, line in enumerate(LAYOUT_TEXT.splitlines())
        for col, ch in enumerate(line)
        if ch == "G"
    }
    order = [(9, 9), (9, 4), (9, 0), (6, 9), (6, 4), (6, 0), (3, 9), (3, 4), (3, 0), (0, 9), (0, 4)]
    assert EVAL_GOALS.dtype == np.float32 and EVAL_GOALS.shape == (11, 2)
    assert [tuple(g) for g in EVAL_GOALS.astype(int)] == order
    assert set(order) == marks == set(LAYOUT.goal_cells)
    np.testing.assert_array_equal(PointMazeEnv().eval_goals(), EVAL_GOALS)


def agent_centroid(image: np.ndarray) -> np.ndarray:
    rows, cols = np.nonzero((image == AGENT_COLOR).all(axis=-1))
    return np.array([cols.mean() + 0.5, rows.mean() + 0.5])


def test_render_shapes_and_disc_position() -> None:
    pos = np.array([[0.0, 0.0], [4.3, 7.1], [9.0, 9.0], [-0.5, 9.5]])
    images = CORE.render(pos)
    assert images.shape == (4, 64, 64, 3) and images.dtype == np.uint8
    u, v = pixel_coordinates(pos, 64)
    for image, cu, cv in zip(images[:3], u[:3], v[:3], strict=True):
        np.testing.assert_allclose(agent_centroid(image), (cu, cv), atol=0.5)
        assert 15 <= (image == AGENT_COLOR).all(-1).sum() <= 25  # area of a r = 2.5 px disc
    assert (images[3, :2, :2] == AGENT_COLOR).all()  # y = 9.5 is the top edge


def test_background_walls_match_layout() -> None:
    for size in (64, 256):
        is_wall = (CORE.background(size) == WALL_COLOR).all(-1)

        def pixel(x: float, y: float, size: int = size) -> tuple[int, int]:
            """(row, column) of the pixel containing world point (x, y)."""
            u, v = pixel_coordinates(np.array([[x, y]]), size)
            return min(int(v[0]), size - 1), min(int(u[0]), size - 1)

        for i in range(11):
            for y in range(10):
                assert is_wall[pixel(i - 0.5, y)] == LAYOUT.vwall[i, y]
                assert is_wall[pixel(y, i - 0.5)] == LAYOUT.hwall[y, i]
                assert not is_wall[pixel(min(i, 9), y)]  # cell centres are floor
        # walls are 1-2 px thick at 64 px: a row through cell centres crosses thin wall runs
        if size == 64:
            for y in range(10):
                row = is_wall[pixel(0, y)[0]].astype(int)
                runs = np.diff(np.flatnonzero(np.diff(np.r_[0, row, 0])))[::2]
                assert runs.max() <= 2


def test_start_is_in_cell_zero_away_from_its_walls() -> None:
    """Uniform in cell (0, 0), at least 0.05 from its walls (its left and bottom ones, the outer
    walls; its right and top sides are open): a 0.05 probe towards the sides it lies on crosses
    no wall."""
    env = PointMazeEnv()
    starts = np.array([env.reset(seed=seed)[1]["state"] for seed in range(2000)])
    assert starts.dtype == np.float32
    assert not LAYOUT.vwall[1, 0] and not LAYOUT.hwall[0, 1]
    assert ((starts >= -0.45 - 1e-7) & (starts < 0.5)).all()
    assert (starts.min(axis=0) < -0.44).all() and (starts.max(axis=0) > 0.49).all()
    probe = starts + 0.05 * np.sign(starts)
    assert not crossed_walls(starts, probe).any()
    # near the open corner (0.5, 0.5) the probe enters (1, 1), walled on its left and bottom
    assert LAYOUT.vwall[1, 1] and LAYOUT.hwall[1, 1]
    assert not (starts > 0.45).all(axis=1).any()
    np.testing.assert_allclose(starts.mean(axis=0), 0.02, atol=0.03)


def cell_walls(cell: np.ndarray) -> dict[str, bool]:
    """Which sides of ``cell`` (x, y) are blocked, read from the layout text."""
    x, y = (int(c) for c in cell)
    lines = LAYOUT_TEXT.splitlines()
    row = lines[2 * (9 - y) + 1]
    return {
        "left": row[4 * x] == "|",
        "right": row[4 * x + 4] == "|",
        "top": lines[2 * (9 - y)][4 * x + 1 : 4 * x + 4] == "---",
        "bottom": lines[2 * (9 - y) + 2][4 * x + 1 : 4 * x + 4] == "---",
    }


def eval_goal_draws(env: PointMazeEnv, index: int, seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.array([env.eval_goal(index, rng) for _ in range(n)])


class ShiftFeed:
    """A stand-in generator whose ``uniform`` returns the given shifts one after another."""

    def __init__(self, shifts: np.ndarray) -> None:
        self.shifts = iter(shifts)

    def uniform(self, low: float, high: float, size: int) -> np.ndarray:
        return next(self.shifts)


def test_eval_goal_rule_is_the_originals_probe() -> None:
    """``sample_goal(min_wall_dist=0.175)``: a candidate uniform in the cell is kept iff the move
    of 0.175 per axis towards the sides it lies on crosses no wall (segment-wall intersection
    here); next to an open side that move may leave the cell first, so a goal can lie closer than
    0.175 to a wall of its cell where that wall ends at the open side (as in the original)."""
    env = PointMazeEnv()
    shifts = np.random.default_rng(0).uniform(-0.5, 0.5, (400, 2))
    close_to_a_wall = 0
    for index, centre in enumerate(EVAL_GOALS):
        candidates = centre + shifts
        clear = ~crossed_walls(candidates, candidates + 0.175 * np.sign(shifts)).any(axis=1)
        kept = np.flatnonzero(clear)
        for k in range(0, kept[-1], 7):
            goal = env.eval_goal(index, ShiftFeed(shifts[k:]))
            np.testing.assert_array_equal(goal, candidates[kept[kept >= k][0]].astype(np.float32))
        inside = (np.abs(shifts) <= 0.325).all(axis=1)  # the probe stays in the cell
        assert (wall_distance(candidates[clear & inside]) >= 0.175 - 1e-9).all()
        close_to_a_wall += (wall_distance(candidates[clear]) < 0.175).sum()
    assert close_to_a_wall > 0


def test_eval_goals_are_drawn_in_their_cell_clear_of_its_walls() -> None:
    """Uniform in the goal's cell and, where the 0.175 probe stays in it, at least 0.175 from
    each of its walls, up to its open sides; a fresh draw each time."""
    env = PointMazeEnv()
    for index, centre in enumerate(EVAL_GOALS):
        goals = eval_goal_draws(env, index, seed=index, n=600)
        assert goals.dtype == np.float32 and goals.shape == (600, 2)
        assert (cells(goals) == centre).all()
        shift = goals - centre
        assert not crossed_walls(goals, goals + 0.175 * np.sign(shift)).any()
        assert len(np.unique(goals, axis=0)) == len(goals)
        inside = (np.abs(shift) <= 0.325).all(axis=1)
        assert (wall_distance(goals[inside]) >= 0.175 - 1e-6).all()
        # The farthest draw towards each side, of those away from the cell's other sides: 0.5 -
        # 0.175 from a wall, up to an open side.
        across = np.abs(shift[:, ::-1]) <= 0.325
        reach = {
            "left": -shift[across[:, 0], 0].min(),
            "right": shift[across[:, 0], 0].max(),
            "bottom": -shift[across[:, 1], 1].min(),
            "top": shift[across[:, 1], 1].max(),
        }
        for side, blocked in cell_walls(centre).items():
            if blocked:
                assert 0.3 < reach[side] <= 0.325 + 1e-6, (index, side, reach[side])
            else:
                assert reach[side] > 0.47, (index, side, reach[side])


def test_eval_goals_reproduce_per_seed() -> None:
    env = PointMazeEnv()
    first = eval_goal_draws(env, 4, seed=3, n=20)
    np.testing.assert_array_equal(first, eval_goal_draws(PointMazeEnv(), 4, seed=3, n=20))
    assert not (first == eval_goal_draws(env, 4, seed=4, n=20)).all(axis=1).any()


def test_actions_scale_linearly_to_095() -> None:
    """The action space is [-1, 1], mapped linearly onto displacements of 0.95 per unit: a = 1
    moves 0.95, a = 0.5 moves 0.475, and 0.96-1 move differently (no dead zone). A move up from
    the start stays below the open top of (0, 0)'s upper neighbour (y = 1.5), so it is free."""
    env = PointMazeEnv()
    assert env.action_space == spaces.Box(-1.0, 1.0, (2,), np.float32)
    for a in (1.0, 0.5, 0.99, 0.97, 0.96, 0.1):
        start = env.reset(seed=4)[1]["state"].astype(np.float64)
        state = env.step(np.float32([0.0, a]))[4]["state"]
        np.testing.assert_allclose(state - start, [0.0, 0.95 * np.float32(a)], atol=1e-6)
    np.testing.assert_array_equal(env.physical_action(np.float32([1, -1])), [0.95, -0.95])
    np.testing.assert_array_equal(env.physical_action(np.float32([0.5, -0.25])), [0.475, -0.2375])
    # outside the action space: clipped to it
    np.testing.assert_array_equal(env.physical_action(np.array([3.0, -1.5])), [0.95, -0.95])


def test_env_steps_never_cross_walls() -> None:
    """The env's float32 states: random actions in [-1, 1] and pushes with |a| = 1."""
    env = PointMazeEnv()
    rng = np.random.default_rng(5)
    pushes = np.array([(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, 1), (1, -1), (-1, -1)])
    old, new = [], []
    for seed in range(60):
        state = env.reset(seed=seed)[1]["state"]
        for t in range(50):
            action = rng.uniform(-1, 1, 2) if t % 2 else pushes[rng.integers(8)]
            _, _, _, _, info = env.step(np.float32(action))
            old.append(state)
            state = info["state"]
            new.append(state)
    old, new = np.array(old), np.array(new)
    assert not crossed_walls(old, new).any()
    assert (wall_distance(new.astype(np.float64)) >= WALL_MARGIN * 0.9).all()
    assert len({tuple(cells(s)) for s in new}) > 15


def test_episodes_reproduce_per_seed() -> None:
    """Same seed, same actions: bit-identical states, repulsions included; another seed differs."""
    actions = np.random.default_rng(6).uniform(-1, 1, (50, 2)).astype(np.float32)
    actions[::2] = np.sign(actions[::2])  # pushes into walls: many repulsion draws

    def states(seed: int) -> np.ndarray:
        env = PointMazeEnv()
        first = env.reset(seed=seed)[1]["state"]
        return np.array([first] + [env.step(a)[4]["state"] for a in actions])

    np.testing.assert_array_equal(states(3), states(3))
    assert not np.array_equal(states(3), states(4))
    # two envs stepped in turn keep their own streams
    a, b = PointMazeEnv(), PointMazeEnv()
    a.reset(seed=3)
    b.reset(seed=3)
    for action in actions:
        sa, sb = a.step(action)[4]["state"], b.step(action)[4]["state"]
        np.testing.assert_array_equal(sa, sb)
    np.testing.assert_array_equal(sa, states(3)[-1])


def test_reset_goals() -> None:
    env = PointMazeEnv()
    goals = {tuple(env.reset(seed=s)[0]["goal"]) for s in range(100)}
    assert goals == {tuple(g) for g in EVAL_GOALS}
    obs, _ = env.reset(seed=3, options={"goal": [4.2, 5.5]})
    np.testing.assert_array_equal(obs["goal"], np.float32([4.2, 5.5]))
    with pytest.raises(GoalError, match=r"outside the goal bounds in dimension 0: 12.0 not in"):
        env.reset(options={"goal": [12.0, -3.0]})  # no longer clipped onto the outer wall
    # the start does not depend on whether a goal was given
    a, _ = env.reset(seed=7)
    b, _ = env.reset(seed=7, options={"goal": [1.0, 1.0]})
    np.testing.assert_array_equal(a["state"], b["state"])
    with pytest.raises(ValueError, match=r"goal must be a finite vector of shape \(2,\)"):
        env.reset(options={"goal": [1.0, 2.0, 3.0]})


def test_pixel_and_state_modes_agree() -> None:
    state_env, pixel_env = PointMazeEnv(pixel=False), PointMazeEnv(pixel=True)
    s_obs, s_info = state_env.reset(seed=11)
    p_obs, p_info = pixel_env.reset(seed=11)
    actions = np.random.default_rng(2).uniform(-1, 1, size=(50, 2)).astype(np.float32)
    for action in actions:
        np.testing.assert_array_equal(s_info["state"], p_info["state"])
        np.testing.assert_array_equal(s_obs["state"], s_info["state"])
        assert p_obs["image"].shape == (64, 64, 3) and p_obs["image"].dtype == np.uint8
        np.testing.assert_array_equal(p_obs["image"], CORE.render(p_info["state"][None])[0])
        u, v = pixel_coordinates(p_info["state"][None].astype(np.float64), 64)
        if 3 < u[0] < 61 and 3 < v[0] < 61:  # disc not cut by the image border
            np.testing.assert_allclose(agent_centroid(p_obs["image"]), (u[0], v[0]), atol=0.5)
        s_obs, s_rew, _, _, s_info = state_env.step(action)
        p_obs, p_rew, _, _, p_info = pixel_env.step(action)
        assert s_rew == p_rew and s_info["success"] == p_info["success"]


def test_goal_image_is_agent_rendered_at_goal() -> None:
    env = PointMazeEnv(pixel=True)
    goal = np.float32([6.0, 4.0])
    obs, _ = env.reset(seed=0, options={"goal": goal})
    expected = CORE.render(goal[None])[0]
    np.testing.assert_array_equal(obs["goal"], expected)
    np.testing.assert_array_equal(env.goal_observation(goal), expected)
    u, v = pixel_coordinates(goal[None].astype(np.float64), 64)
    np.testing.assert_allclose(agent_centroid(obs["goal"]), (u[0], v[0]), atol=0.5)
    np.testing.assert_array_equal(PointMazeEnv().goal_observation(goal), goal)


@pytest.mark.parametrize("name", ["pointmaze", "pointmaze-pixel"])
@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_env_checker(name: str, render_mode: str | None) -> None:
    env = make_env(name, render_mode=render_mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=False)


def test_render_modes() -> None:
    env = PointMazeEnv(render_mode="rgb_array")
    env.reset(seed=0, options={"goal": [9.0, 9.0]})
    frame = env.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8
    assert (frame == AGENT_COLOR).all(-1).any() and (frame == GOAL_COLOR).all(-1).any()
    assert PointMazeEnv().render() is None
    with pytest.raises(ValueError, match="unsupported render_mode 'human'"):
        PointMazeEnv(render_mode="human")


def test_success_threshold() -> None:
    env = PointMazeEnv()
    direction = np.array([0.6, 0.8])
    state = np.float32([3.0, 4.0])
    assert env.success(state, state + 0.14 * direction)
    assert not env.success(state, state + 0.16 * direction)
    for dist, expected in [(0.14, True), (0.16, False)]:
        obs, _ = env.reset(seed=5)
        goal = obs["state"] + dist * direction
        env.reset(seed=5, options={"goal": goal})
        _, reward, _, _, info = env.step(np.zeros(2, dtype=np.float32))
        assert info["success"] is expected and info["success_cell"] is True
        assert reward == float(expected)


def test_lenient_success_is_07_from_the_goal_cells_centre() -> None:
    """The original's ``metric_success_cell``: L2 < 0.7 to the centre of the goal's cell, whatever
    the goal's position in it; a neighbouring cell counts, a far corner of its own does not."""
    env = PointMazeEnv()
    goal = np.float32([3.2, 3.9])  # in cell (3, 4)
    assert env.success_cell(np.float32([3.6, 4.0]), goal)  # 0.6 from (3, 4), in cell (4, 4)
    assert env.success_cell(np.float32([3.0, 3.45]), goal)  # 0.55 from it, in cell (3, 3)
    assert not env.success_cell(np.float32([3.8, 4.0]), goal)  # 0.8
    assert not env.success_cell(np.float32([3.499, 4.499]), goal)  # 0.706, in cell (3, 4)
    assert env.success_cell(np.float32([3.49, 4.49]), goal)  # 0.693
    # The info of every step carries it: starts in cell (0, 0), a goal in cell (1, 0).
    seen = set()
    for seed in range(40):
        start, _ = env.reset(seed=seed)
        _, info = env.set_goal(np.float32([0.8, 0.2]))
        expected = bool(np.linalg.norm(start["state"] - [1.0, 0.0]) < 0.7)
        assert info["success_cell"] is expected
        seen.add(expected)
    assert seen == {True, False}


def test_truncation_after_50_steps() -> None:
    env = PointMazeEnv()
    env.reset(seed=0)
    for t in range(1, 51):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert terminated is False
        assert truncated is (t == 50)

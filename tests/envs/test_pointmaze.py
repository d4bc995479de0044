"""Tests of the Point Maze dynamics, rendering and gymnasium environment."""

from __future__ import annotations

import warnings
from collections import deque
from importlib.resources import files

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from peg.envs.pointmaze import (
    AGENT_COLOR,
    EVAL_GOALS,
    GOAL_COLOR,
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

LAYOUT = load_layout()
CORE = PointMazeCore()
LAYOUT_TEXT = files("peg").joinpath("data/pointmaze_layout.txt").read_text()


def cells(pos: np.ndarray) -> np.ndarray:
    return np.clip(np.floor(pos + 0.5), 0, 9).astype(int)


def assert_legal_step(old: np.ndarray, action: np.ndarray, new: np.ndarray) -> None:
    """The cell transition goes through open boundaries on an x-then-y path, positions stay in the
    domain, and each axis moves by the clipped action unless a blocked wall stopped it."""
    assert np.isfinite(new).all()
    assert ((new >= -0.5) & (new < 9.5)).all()
    c0, c1 = cells(old), cells(new)
    step = c1 - c0
    assert (np.abs(step) <= 1).all()
    bx = c0[:, 0] + (step[:, 0] > 0)
    assert not ((step[:, 0] != 0) & LAYOUT.vwall[bx, c0[:, 1]]).any(), "crossed a vertical wall"
    by = c0[:, 1] + (step[:, 1] > 0)
    assert not ((step[:, 1] != 0) & LAYOUT.hwall[c1[:, 0], by]).any(), "crossed a horizontal wall"

    target = old + np.clip(action, -0.95, 0.95)
    walls = (LAYOUT.vwall, LAYOUT.hwall.T)  # walls[axis][boundary, cell on the other axis]
    tol = 1e-9
    # The x move happens in the old row, the y move in the new column.
    move_other = (c0[:, 1], c1[:, 0])
    for axis in (0, 1):
        x, t, c = new[:, axis], target[:, axis], c1[:, axis]
        lo, hi = c - 0.5 + WALL_MARGIN, c + 0.5 - WALL_MARGIN
        stopped_lo = walls[axis][c, move_other[axis]] & np.isclose(x, lo, 0, tol) & (t <= lo + tol)
        stopped_hi = (
            walls[axis][c + 1, move_other[axis]] & np.isclose(x, hi, 0, tol) & (t >= hi - tol)
        )
        # Final-cell walls: never closer than the margin, nudged by at most the margin.
        final_lo, final_hi = walls[axis][c, c1[:, 1 - axis]], walls[axis][c + 1, c1[:, 1 - axis]]
        assert not (final_lo & (x < lo - tol)).any() and not (final_hi & (x > hi + tol)).any()
        near = np.abs(x - t) <= WALL_MARGIN + tol
        nudged = near & (
            (final_lo & np.isclose(x, lo, 0, tol)) | (final_hi & np.isclose(x, hi, 0, tol))
        )
        free = np.isclose(x, t, rtol=0, atol=1e-12)
        assert (free | stopped_lo | stopped_hi | nudged).all(), "moved unlike the action and walls"


def rollout(pos: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Step ``pos`` (N, 2) through ``actions`` (T, N, 2), checking every step."""
    for action in actions:
        new = CORE.step(pos, action)
        assert_legal_step(pos, action, new)
        pos = new
    return pos


boundaries = [k - 0.5 for k in range(11)]
special_coords = sorted(
    {b + d for b in boundaries for d in (0.0, 1e-6, -1e-6, WALL_MARGIN, -WALL_MARGIN)}
    | set(range(10))
)
coordinate = st.one_of(
    st.floats(-0.5, 9.5),
    st.sampled_from([c for c in special_coords if -0.5 <= c <= 9.5]),
)
action_component = st.one_of(
    st.floats(-1.5, 1.5),
    st.sampled_from([0.0, 0.95, -0.95, 1.0, -1.0, 1.5, -1.5, 0.5, -0.5, 0.45, 1e-6, -1e-6]),
)


@settings(max_examples=150, deadline=None)
@given(
    pos=arrays(np.float64, st.tuples(st.integers(1, 8), st.just(2)), elements=coordinate),
    data=st.data(),
)
def test_random_actions_never_cross_walls(pos: np.ndarray, data: st.DataObject) -> None:
    steps = data.draw(st.integers(1, 15))
    actions = data.draw(arrays(np.float64, (steps, len(pos), 2), elements=action_component))
    rollout(pos, actions)


push_actions = [
    (sx * ax, sy * ay)
    for ax, ay in [(0.95, 0.0), (0.95, 0.95), (0.95, 1e-7), (0.95, 0.3), (0.05, 0.95), (1.0, 0.5)]
    for sx in (1, -1)
    for sy in (1, -1)
] + [(ay, ax) for ax, ay in [(0.95, 1e-7), (0.95, 0.3), (1.0, 0.5)]]


@settings(max_examples=150, deadline=None)
@given(
    cell=st.tuples(st.integers(0, 9), st.integers(0, 9)),
    offset=st.tuples(st.sampled_from([-0.5, -0.2, 0.0, 0.2, 0.5 - 1e-6])),
    pushes=st.lists(st.tuples(st.sampled_from(push_actions), st.integers(1, 4)), max_size=12),
)
def test_pushing_along_walls_and_into_corners(
    cell: tuple[int, int], offset: tuple[float], pushes: list[tuple[tuple[float, float], int]]
) -> None:
    pos = np.array([cell], dtype=np.float64) + offset[0]
    actions = [a for a, repeat in pushes for _ in range(repeat)]
    if actions:
        rollout(pos, np.array(actions, dtype=np.float64)[:, None, :])


def test_many_random_points_never_cross_walls() -> None:
    rng = np.random.default_rng(0)
    pos = rng.uniform(-0.5, 9.5, size=(2048, 2))
    actions = rng.uniform(-1.2, 1.2, size=(150, 2048, 2))
    # Every third step is a max-size axis-aligned push, which runs points along walls.
    actions[::3] = 0.95 * np.sign(actions[::3]) * (rng.random((50, 2048, 1)) < [0.5, 0.5])
    rollout(pos, actions)


def test_sliding_and_corners() -> None:
    m = WALL_MARGIN
    cases = {
        # diagonal into the outer bottom wall slides along it
        ((0.0, 0.0), (0.3, -0.95)): (0.3, -0.5 + m),
        ((0.0, 0.0), (-0.95, -0.95)): (-0.5 + m, -0.5 + m),
        # vertical wall between (2, 0) and (3, 0); the boundary above (2, 0) is open
        ((2.0, 0.0), (0.95, 0.6)): (2.5 - m, 0.6),
        ((9.0, 9.0), (0.95, 0.95)): (9.5 - m, 9.5 - m),
        # exactly on the open boundary between (0, 0) and (1, 0), unclipped action
        ((0.5, 0.0), (-2.0, 0.0)): (-0.45, 0.0),
    }
    for (pos, action), expected in cases.items():
        new = CORE.step(np.array([pos]), np.array([action]))[0]
        np.testing.assert_allclose(new, expected, rtol=0, atol=1e-12)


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
    with pytest.raises(ValueError):
        parse_layout(LAYOUT_TEXT.replace("| S", "  S"))  # opens the outer wall
    with pytest.raises(ValueError):
        parse_layout("\n".join(LAYOUT_TEXT.splitlines()[:-2]))
    with pytest.raises(ValueError):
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
        ends = cells(CORE.step(centres, np.tile(push, (100, 1))))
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


def test_vectorised_core_equals_single_points() -> None:
    rng = np.random.default_rng(1)
    pos = rng.uniform(-0.5, 9.5, size=(64, 2))
    for _ in range(20):
        action = rng.uniform(-1.2, 1.2, size=(64, 2))
        batched = CORE.step(pos, action)
        single = np.concatenate(
            [CORE.step(p[None], a[None]) for p, a in zip(pos, action, strict=True)]
        )
        np.testing.assert_array_equal(batched, single)
        images = CORE.render(batched)
        np.testing.assert_array_equal(images[[5, 40]], CORE.render(batched[[5, 40]]))
        pos = batched


def test_core_rejects_bad_input() -> None:
    with pytest.raises(ValueError):
        CORE.step(np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError):
        CORE.step(np.array([[10.0, 0.0]]), np.zeros((1, 2)))
    with pytest.raises(ValueError):
        CORE.step(np.zeros((1, 2)), np.array([[np.nan, 0.0]]))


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


def test_start_is_inside_cell_zero() -> None:
    env = PointMazeEnv()
    for seed in range(200):
        _, info = env.reset(seed=seed)
        state = info["state"]
        assert state.dtype == np.float32 and state.shape == (2,)
        assert (np.abs(state) < 0.5).all()


def test_reset_goals() -> None:
    env = PointMazeEnv()
    goals = {tuple(env.reset(seed=s)[0]["goal"]) for s in range(100)}
    assert goals == {tuple(g) for g in EVAL_GOALS}
    obs, _ = env.reset(seed=3, options={"goal": [4.2, 5.5]})
    np.testing.assert_array_equal(obs["goal"], np.float32([4.2, 5.5]))
    obs, _ = env.reset(options={"goal": [12.0, -3.0]})
    np.testing.assert_array_equal(obs["goal"], [9.5, -0.5])
    # the start does not depend on whether a goal was given
    a, _ = env.reset(seed=7)
    b, _ = env.reset(seed=7, options={"goal": [1.0, 1.0]})
    np.testing.assert_array_equal(a["state"], b["state"])
    with pytest.raises(ValueError):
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
    with pytest.raises(ValueError):
        PointMazeEnv(render_mode="human")


def test_success_threshold() -> None:
    env = PointMazeEnv()
    direction = np.array([0.6, 0.8])
    state = np.float32([3.0, 4.0])
    assert env.success(state, state + 0.14 * direction)
    assert not env.success(state, state + 0.16 * direction)
    assert env.success_cell(np.float32([3.4, 4.4]), np.float32([3.0, 4.0]))
    assert not env.success_cell(np.float32([3.6, 4.0]), np.float32([3.0, 4.0]))
    for dist, expected in [(0.14, True), (0.16, False)]:
        obs, _ = env.reset(seed=5)
        goal = obs["state"] + dist * direction
        env.reset(seed=5, options={"goal": goal})
        _, reward, _, _, info = env.step(np.zeros(2, dtype=np.float32))
        assert info["success"] is expected and info["success_cell"] is True
        assert reward == float(expected)


def test_truncation_after_50_steps() -> None:
    env = PointMazeEnv()
    env.reset(seed=0)
    for t in range(1, 51):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert terminated is False
        assert truncated is (t == 50)

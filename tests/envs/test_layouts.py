"""Point Maze on layout files: the shipped maze unchanged (a fingerprint taken before layouts
existed), the loader's checks, a second layout (8x6) through the simulator and the CLI, and the
goals Point Maze refuses."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from hypothesis import given, settings
from hypothesis import strategies as st

from peg import config as config_lib
from peg.cli import parse_train_config
from peg.envs.pointmaze import (
    MAX_ACTION,
    LayoutError,
    PointMazeCore,
    PointMazeEnv,
    bfs_distances,
    load_layout,
    parse_layout,
)
from peg.envs.registry import make_env
from peg.errors import GoalError
from peg.run.rundir import check_run_dir

LAYOUT_8X6 = str(Path(__file__).parent / "data" / "maze_8x6.txt")
# runs/study/cpu/config.yaml as peg wrote it at 6b2fbad (revision 3, before the pointmaze and gym
# sections): `peg train --preset cpu --seed 0 --steps 25000 --logdir runs/study/cpu --no-progress`.
LEGACY_CONFIG = Path(__file__).parent / "data" / "legacy_config_rev3.yaml"


def _h(*arrays: np.ndarray) -> str:
    m = hashlib.sha256()
    for a in arrays:
        m.update(np.ascontiguousarray(a).tobytes())
    return m.hexdigest()[:16]


def test_shipped_maze_is_bit_identical_to_before_layout_files() -> None:
    """Hashes recorded with the code before layout files (6b2fbad): seeded random-action
    episodes with resets, wall-hugging moves, starts, evaluation goal draws, renders, pixel
    observations, the presets' configs (without the sections added since) and the planner's
    initial distribution."""
    env = make_env("pointmaze")
    rng = np.random.default_rng(0)
    rows = []
    for ep in range(6):
        o, info = env.reset(seed=ep if ep % 2 == 0 else None)
        rows += [
            o["state"],
            o["goal"],
            np.float32(info["success"]),
            np.float32(info["success_cell"]),
        ]
        for _ in range(500):
            o, r, _, trunc, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            rows += [o["state"], o["goal"], np.float32(r), np.float32(info["success_cell"])]
            rows.append(np.float32(trunc))
    assert _h(*rows) == "f3d5604efb91aa41"
    env.reset(seed=7, options={"goal": np.array([3.0, 4.0])})
    hug = [
        env.step(np.sign(rng.uniform(-1, 1, 2)).astype(np.float32))[0]["state"] for _ in range(2000)
    ]
    assert _h(*hug) == "8abaf83a8910ff70"
    starts = [make_env("pointmaze").reset(seed=s)[0]["state"] for s in range(50)]
    assert _h(*starts) == "78c1745141afef92"
    g = np.random.default_rng(3)
    assert _h(*[env.eval_goal(i, g) for _ in range(5) for i in range(11)]) == "e3b0d497f2d140f4"
    assert _h(env.eval_goals()) == "f1f92e560fb6747b"
    assert str(env.observation_space) == (
        "Dict('goal': Box(-0.5, 9.5, (2,), float32), 'state': Box(-0.5, 9.5, (2,), float32))"
    )
    assert (env.goal_low.tolist(), env.goal_high.tolist()) == ([-0.5, -0.5], [9.5, 9.5])
    background, extent = env.position_map()
    assert (_h(background), extent) == ("979fb3e310001667", (-0.5, 9.5, -0.5, 9.5))
    assert _h(env.render_state(np.array([2.3, 4.1]), np.array([7.0, 8.0]))) == "ca31bea8441d5a4c"
    env.render_mode = "rgb_array"
    assert _h(env.render()) == "d817f48bea6f59a4"
    pixel = make_env("pointmaze-pixel")
    o, _ = pixel.reset(seed=1)
    frames = [o["image"], o["goal"]]
    frames += [pixel.step(rng.uniform(-1, 1, 2).astype(np.float32))[0]["image"] for _ in range(60)]
    assert _h(*frames) == "7ce07c5d37ca4dd6"
    expected = {
        ("pointmaze", "debug"): "cb96ac1dd194ec9e",
        ("pointmaze-pixel", "debug"): "e65372b7afaf0347",
        # The cpu preset as issue 24's preset study chose it (128 units, 200 starts, fp32).
        ("pointmaze", "cpu"): "2d62a79db7ea3a54",
        ("pointmaze-pixel", "cpu"): "fd0ad0a3eb591ccb",
        ("pointmaze", "paper"): "8ac647f32f8fd241",
        ("pointmaze-pixel", "paper"): "6d5727ae0e7facf4",
    }
    for (name, preset), digest in expected.items():
        d = config_lib.to_dict(config_lib.base_config(name, (preset,)))
        d.pop("pointmaze")
        d.pop("gym")
        assert hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16] == digest
    # The shipped layout's planner values through the layout rule are the preset's own.
    preset = config_lib.ENV_PRESETS["pointmaze"]
    for key, value in config_lib.pointmaze_layout_preset(None).items():
        assert preset[key] == value, key


def test_legacy_config_resumes_unchanged(tmp_path: Path) -> None:
    """A revision-3 config.yaml written before the pointmaze and gym sections existed matches
    what its command resolves to now (no field is seen as changed on resume)."""
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(LEGACY_CONFIG, run / "config.yaml")
    args = ["--preset", "cpu", "--seed", "0", "--steps", "25000", "--no-progress"]
    # The cpu preset's values when this config was written (issue 24 changed the preset since).
    args += ["--model.units", "200", "--behavior.units", "200", "--behavior.imagine-starts", "400"]
    args += ["--precision", "auto"]
    cfg = parse_train_config([*args, "--logdir", str(run)])
    assert check_run_dir(run, cfg) is True
    assert (run / "config.yaml").read_bytes() == LEGACY_CONFIG.read_bytes()


def test_layout_file_sets_bounds_start_goals_and_planner() -> None:
    maze = load_layout(LAYOUT_8X6)
    assert (maze.width, maze.height, maze.start_cell) == (8, 6, (0, 0))
    assert maze.goal_cells == ((7, 5), (0, 1)) and maze.goals_marked
    env = make_env("pointmaze", layout=LAYOUT_8X6)
    np.testing.assert_array_equal(env.goal_low, [-0.5, -0.5])
    np.testing.assert_array_equal(env.goal_high, [7.5, 5.5])
    np.testing.assert_array_equal(env.eval_goals(), [[7, 5], [0, 1]])
    starts = np.array([env.reset(seed=s)[0]["state"] for s in range(200)])
    assert (maze.cell_of(starts) == 0).all()
    cfg = config_lib.base_config("pointmaze", ("debug",), LAYOUT_8X6)
    assert cfg.pointmaze.layout == LAYOUT_8X6
    assert (cfg.planner.init_mean, cfg.planner.search_high) == ((0.0, 0.0), (8.0, 6.0))
    assert cfg.planner.init_std == pytest.approx(3.2)
    # The image is square: the 8x6 maze centred, the margin drawn as wall.
    background, extent = env.position_map(64)
    assert extent == (-0.5, 7.5, -1.5, 6.5)
    assert (background[:6] == background[0, 0]).all() and (
        background[-6:] == background[0, 0]
    ).all()
    pixel = make_env("pointmaze-pixel", layout=LAYOUT_8X6)
    assert pixel.reset(seed=0)[0]["image"].shape == (64, 64, 3)


def test_without_goal_marks_the_farthest_cells_are_the_goals(tmp_path: Path) -> None:
    path = tmp_path / "maze.txt"
    path.write_text(Path(LAYOUT_8X6).read_text().replace("G", " "))
    maze = load_layout(str(path))
    dist = bfs_distances(maze, maze.start_cell)
    assert not maze.goals_marked and len(maze.goal_cells) == 5
    assert maze.goal_cells[0] == (5, 5) and dist[5, 5] == dist.max() == 14
    far = sorted(dist.ravel().tolist(), reverse=True)[:5]
    assert [dist[c] for c in maze.goal_cells] == far


def _text(rows: list[str]) -> str:
    return "\n".join(rows) + "\n"


SMALL = ["+---+---+", "| S   G |", "+---+---+"]


def test_loader_rejects_bad_files_with_one_line() -> None:
    assert parse_layout(_text(SMALL)).goal_cells == ((1, 0),)
    cases = {
        "ragged": (["+---+---+", "| S   G  |", "+---+---+"], "line 2 has 10 characters, line 1"),
        "no start": (["+---+---+", "|     G |", "+---+---+"], "needs exactly one start cell"),
        "two starts": (["+---+---+", "| S   S |", "+---+---+"], "found 2"),
        "bad mark": (["+---+---+", "| S   X |", "+---+---+"], "line 2: unknown cell mark 'X'"),
        "bad wall": (["+---+-x-+", "| S   G |", "+---+---+"], "line 1: malformed wall row"),
        "open": (["+---+---+", "  S   G |", "+---+---+"], "closed by outer walls"),
        "even lines": (["+---+---+", "| S   G |"], "odd number"),
        "unreachable goal": (
            ["+---+---+", "| S | G |", "+---+---+"],
            r"'G' at \(1, 0\) is unreach",
        ),
    }
    for what, (rows, message) in cases.items():
        with pytest.raises(LayoutError, match=message) as e:
            parse_layout(_text(rows), "m.txt")
        assert "\n" not in str(e.value) and str(e.value).startswith("m.txt: "), what
    with pytest.raises(LayoutError, match="cannot read maze layout"):
        load_layout("/nonexistent/maze.txt")


def test_loader_warns_about_unreachable_free_cells() -> None:
    rows = ["+---+---+---+", "| S   G |   |", "+---+---+---+"]
    with pytest.warns(UserWarning, match=r"1 cells are unreachable from 'S': \(2, 0\)"):
        maze = parse_layout(_text(rows))
    assert maze.reachable.tolist() == [[True], [True], [False]]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parse_layout(Path(LAYOUT_8X6).read_text())


def _crosses_wall(maze, start: np.ndarray, end: np.ndarray) -> bool:
    """Whether no path of at most one x and one y step through open boundaries joins the two
    cells (a move of under one cell per axis that crossed no wall has one)."""
    (x0, y0), (x1, y1) = maze.cell_of(start), maze.cell_of(end)

    def open_x(x: int, y: int, to: int) -> bool:
        return x == to or not maze.vwall[max(x, to), y]

    def open_y(x: int, y: int, to: int) -> bool:
        return y == to or not maze.hwall[x, max(y, to)]

    x_first = open_x(x0, y0, x1) and open_y(x1, y0, y1)
    y_first = open_y(x0, y0, y1) and open_x(x0, y1, x1)
    return not (x_first or y_first)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.floats(-0.5, 7.499), min_size=1, max_size=1),
    st.lists(st.floats(-0.5, 5.499), min_size=1, max_size=1),
    st.lists(st.floats(-MAX_ACTION, MAX_ACTION), min_size=2, max_size=2),
    st.integers(0, 2**31),
)
def test_no_move_crosses_a_wall_of_the_second_layout(xs, ys, delta, seed) -> None:
    maze = load_layout(LAYOUT_8X6)
    core = PointMazeCore(maze)
    start = np.array([[xs[0], ys[0]]])
    end = core.step(start, np.array([delta]), np.random.default_rng(seed))
    assert ((end >= maze.low) & (end < maze.high)).all()
    assert not _crosses_wall(maze, start[0], end[0])


def test_random_walks_in_the_second_layout_stay_in_reachable_cells() -> None:
    maze = load_layout(LAYOUT_8X6)
    core = PointMazeCore(maze)
    rng = np.random.default_rng(0)
    pos = np.zeros((64, 2))
    for _ in range(300):
        new = core.step(pos, rng.uniform(-MAX_ACTION, MAX_ACTION, pos.shape), rng)
        for a, b in zip(pos, new, strict=True):
            assert not _crosses_wall(maze, a, b)
        pos = new


def test_bad_goals_and_step_before_reset() -> None:
    env = PointMazeEnv()
    with pytest.raises(ResetNeeded, match="call reset"):
        env.step(np.zeros(2, np.float32))
    env.reset(seed=0)
    with pytest.raises(GoalError, match=r"outside the goal bounds in dimension 1: 9.6"):
        env.set_goal(np.array([1.0, 9.6]))
    env.set_goal(np.array([9.5, -0.5]))  # on the outer wall, where pickers' clipping puts goals
    rows = ["+---+---+---+", "| S   G |   |", "+---+---+---+"]
    with pytest.warns(UserWarning):
        maze = parse_layout(_text(rows))
    walled = PointMazeEnv()
    walled.layout, walled._reachable = maze, maze.reachable
    walled.goal_low, walled.goal_high = maze.low, maze.high
    with pytest.raises(GoalError, match=r"in cell \(2, 0\), which is unreachable"):
        walled.set_goal(np.array([2.0, 0.0]))
    # A picked goal there is moved to the nearest reachable cell instead.
    np.testing.assert_array_equal(walled.feasible_goal(np.array([2.2, 0.1])), [1.0, 0.0])
    np.testing.assert_array_equal(env.feasible_goal(np.array([9.5, 3.2])), np.float32([9.5, 3.2]))


def _peg(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "peg.cli", *args], capture_output=True, text=True, timeout=600
    )


@pytest.mark.slow
def test_second_layout_trains_evaluates_and_resumes(tmp_path: Path) -> None:
    run = tmp_path / "run"
    train = ["train", "--preset", "debug", "--pointmaze.layout", LAYOUT_8X6]
    train += ["--logdir", str(run), "--no-progress", "--device", "cpu"]
    first = _peg(*train, "--steps", "300")
    assert first.returncode == 0, first.stderr
    saved = (run / "config.yaml").read_text()
    assert f"layout: {LAYOUT_8X6}" in saved and "- 8.0\n  - 6.0" in saved
    again = _peg(*train, "--steps", "400")
    assert again.returncode == 0, again.stderr
    assert json.loads(again.stdout.splitlines()[-1])["env_steps"] == 400
    result = _peg("eval", "--logdir", str(run))
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout.splitlines()[-1])
    assert out["goals"] == [[7.0, 5.0], [0.0, 1.0]] and out["env_steps"] == 400
    maze = load_layout(LAYOUT_8X6)
    states = np.concatenate(
        [np.load(p)["state"] for p in sorted((run / "replay").glob("ep-*.npz"))]
    )
    assert ((states >= maze.low) & (states <= maze.high)).all()

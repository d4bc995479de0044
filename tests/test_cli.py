"""End-to-end runs of the `peg` command in a subprocess, and its handling of bad input."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from peg.run.logger import read_metrics

PEG = [sys.executable, "-m", "peg.cli"]


def peg(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*PEG, *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=600,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )


def script_lines(*command: str) -> list[dict]:
    """The JSON lines that a benchmark script (its path and arguments) prints; it must exit 0."""
    out = subprocess.run([sys.executable, *command], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return [json.loads(line) for line in out.stdout.splitlines()]


def assert_refused(*command: str, named: str) -> None:
    """A benchmark script refuses its arguments: exit code 2 and a last line naming `named`,
    never a traceback."""
    out = subprocess.run([sys.executable, *command], capture_output=True, text=True, timeout=600)
    assert out.returncode == 2 and named in out.stderr.strip().splitlines()[-1]
    assert "Traceback" not in out.stderr


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory, request):
    """A debug run on the --device option's device."""
    logdir = tmp_path_factory.mktemp("runs") / "debug"
    device = request.config.getoption("--device")
    first = peg(
        "train",
        "--env",
        "pointmaze",
        "--preset",
        "debug",
        "--steps",
        "500",
        "--logdir",
        str(logdir),
        "--no-progress",
        "--device",
        device,
    )
    assert first.returncode == 0, first.stderr
    return logdir, first, device


@pytest.mark.slow
@pytest.mark.device
def test_train_evaluates_checkpoints_and_resumes(trained_run):
    logdir, first, device = trained_run
    result = json.loads(first.stdout.strip().splitlines()[-1])
    assert result["env_steps"] == 500
    events = read_metrics(logdir / "metrics.jsonl")
    assert any("eval/success_mean" in e for e in events)
    assert any("train/wm/loss" in e for e in events)
    assert any("eval/success/goal_10" in e for e in events)
    assert (logdir / "config.yaml").exists() and list((logdir / "tensorboard").iterdir())
    ckpts = sorted((logdir / "checkpoints").glob("ckpt-*.pt"))
    assert ckpts
    episodes_before = len(list((logdir / "replay").glob("ep-*.npz")))
    assert episodes_before == 10

    again = peg(
        "train",
        "--env",
        "pointmaze",
        "--preset",
        "debug",
        "--steps",
        "700",
        "--logdir",
        str(logdir),
        "--no-progress",
        "--device",
        device,
    )
    assert again.returncode == 0, again.stderr
    assert json.loads(again.stdout.strip().splitlines()[-1])["env_steps"] == 700
    files = sorted((logdir / "replay").glob("ep-*.npz"))
    # Episodes continue from the last index: no repeat, no gap.
    assert [int(p.name.split("-")[1]) for p in files] == list(range(14))
    steps = [e["step"] for e in read_metrics(logdir / "metrics.jsonl")]
    assert max(steps) == 700 and steps == sorted(steps)


@pytest.mark.slow
def test_eval_command_prints_json(trained_run):
    logdir, *_ = trained_run
    out = peg("eval", "--logdir", str(logdir))
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert set(result) >= {"success_mean", "success_per_goal", "env_steps"}
    assert len(result["success_per_goal"]) == 11


@pytest.mark.slow
def test_eval_precision_override(trained_run):
    logdir, *_ = trained_run
    out = peg("eval", "--logdir", str(logdir), "--episodes", "1", "--precision", "fp32")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["precision"] == "fp32"
    bad = peg("eval", "--logdir", str(logdir), "--precision", "fp64")
    assert bad.returncode == 2, bad.stderr
    (line,) = bad.stderr.strip().splitlines()  # one line, no traceback
    assert line.startswith("peg: error:") and "fp64" in line and "bf16" in line, line


@pytest.mark.slow
def test_eval_is_reproducible_whatever_the_global_rng(trained_run, monkeypatch):
    """The posterior is sampled while acting: `peg eval --seed S` must fix those samples too."""
    import torch

    from peg.run import evaluate

    logdir, *_ = trained_run
    recorded = []

    def recording(*args, **kwargs):
        episodes = goal_episodes(*args, **kwargs)
        recorded.append(np.concatenate([ep["state"] for ep in episodes]))
        return episodes

    goal_episodes = evaluate.goal_episodes
    monkeypatch.setattr(evaluate, "goal_episodes", recording)
    results = []
    for other_seed in (1, 2):
        torch.manual_seed(other_seed)
        results.append(evaluate.evaluate_run(logdir, episodes=1, seed=0))
    assert results[0] == results[1]
    np.testing.assert_array_equal(recorded[0], recorded[1])


FITNESS_MAP = Path(__file__).parents[1] / "benchmarks" / "fitness_map.py"


@pytest.mark.slow
def test_fitness_map_scores_every_cell_and_counts_the_replay(trained_run, tmp_path):
    """benchmarks/fitness_map.py on a real run: one fitness per reachable cell, the visits of
    every cell as the replay's states give them, the best cells in fitness order; a directory
    without episodes is refused in one line."""
    from peg.envs.pointmaze import load_layout
    from peg.report.figures import iter_episodes

    logdir, *_ = trained_run
    args = [str(logdir), "--out", str(tmp_path / "map.png"), "--samples", "2", "--searches", "2"]
    (report,) = script_lines(str(FITNESS_MAP), *args)
    rows = report["per_cell"]["rows"]
    assert len(rows) == 100 and len({(r[0], r[1]) for r in rows}) == 100
    maze = load_layout(None)
    expected = np.zeros((10, 10), int)
    for ep in iter_episodes(logdir / "replay"):  # the debug run's every episode ends by 500 steps
        np.add.at(expected, tuple(maze.cell_of(ep["state"][:, :2]).T), 1)
    assert {(r[0], r[1]): r[4] for r in rows} == {
        (x, y): int(expected[x, y]) for x in range(10) for y in range(10)
    }
    best = [b["fitness"] for b in report["best_cells"]]
    assert best == sorted(best, reverse=True) and best[0] == max(r[2] for r in rows)
    assert len(report["search_means"]) == report["searches"] == 2
    fitness = {(r[0], r[1]): r[2] for r in rows}
    ends = [tuple(maze.cell_of(np.array(mean)).tolist()) for mean in report["search_means"]]
    assert report["search_cells_visits"] == [int(expected[c]) for c in ends]
    assert report["search_cells_fitness_percentile"] == [  # a cell apart at most: rows are rounded
        pytest.approx(np.mean([f < fitness[c] for f in fitness.values()]), abs=0.011) for c in ends
    ]
    column = report["per_cell"]["columns"].index
    ends = report["imagined_end_in_goal_cell"]  # per goal in its column, and by group
    for group, seen in (("visited_goals", True), ("unvisited_goals", False)):
        shares = [r[column("imagined_end_in_goal_cell")] for r in rows if (r[4] > 0) == seen]
        assert ends[group] == (pytest.approx(np.mean(shares), abs=1e-3) if shares else None)
    steps = [r[column("temporal_distance_from_start")] for r in rows]  # D from the start
    assert all(np.isfinite(steps)) and len(set(steps)) > 1
    states = report["imagined_states_in_unvisited_cells"]
    horizon = yaml.safe_load((logdir / "config.yaml").read_text())["planner"]["horizon"]
    assert states["of"] == 2 * horizon * 100 and 0 <= states["count"] <= states["of"]
    assert (report["intrinsic_reward_of_imagined_states"]["unvisited_cells"] is None) == (
        states["count"] == 0
    )
    real = report["intrinsic_reward_of_real_states"]  # quarters of 64 x 50 states by visits
    assert real["states"] == 64 * 50 and len(real["by_visits_quarter"]) == 4
    top = max(r[4] for r in rows)  # the quarters' visit bounds are counts of real cells
    assert all(0 < lo <= hi <= top for lo, hi in (q["visits"] for q in real["by_visits_quarter"]))
    near = report["feature_distance_to_real_states"]
    assert near["imagined_in_visited_cells"] > 0
    assert (near["imagined_in_unvisited_cells"] is None) == (states["count"] == 0)
    assert (tmp_path / "map.png").stat().st_size > 0

    bare = tmp_path / "milestone"  # a kept milestone: config and checkpoints, no replay
    bare.mkdir()
    shutil.copy(logdir / "config.yaml", bare)
    shutil.copytree(logdir / "checkpoints", bare / "checkpoints")
    assert_refused(str(FITNESS_MAP), str(bare), "--out", str(tmp_path / "x.png"), named="--replay")


ENSEMBLE_WHATIF = FITNESS_MAP.with_name("ensemble_whatif.py")


@pytest.mark.slow
def test_ensemble_whatif_scores_as_the_probe_does(trained_run, tmp_path):
    """benchmarks/ensemble_whatif.py on a real run: the run's own ensemble gets the fitness
    probe's rewards on the same imagined states (same seed); it and a fresh ensemble report
    before and at each interval of their training; a malformed size is refused in one line."""
    logdir, *_ = trained_run
    common = [str(logdir), "--samples", "2"]
    out = ["--out", str(tmp_path / "m.png")]
    (probe,) = script_lines(str(FITNESS_MAP), *common, "--searches", "1", *out)
    whatif = [str(ENSEMBLE_WHATIF), *common, "--replay", str(logdir)]
    lines = script_lines(
        *whatif, "--ensembles", "own", "2x2x16", "--updates", "4", "--report-every", "2"
    )
    assert [(x["ensemble"], x["updates"]) for x in lines] == [
        (name, step) for name in ("the run's (3x2x32)", "fresh 2x2x16") for step in (0, 2, 4)
    ]
    expected = probe["intrinsic_reward_of_imagined_states"]
    own = lines[0]["imagined_reward"]
    for group, value in expected.items():
        assert own[group] == (None if value is None else pytest.approx(value, abs=1e-4))
    assert all((x["train_loss"] is None) == (x["updates"] == 0) for x in lines)
    assert all(x["train_loss"] > 0 for x in lines if x["updates"])
    assert lines[2]["imagined_reward"] != own  # the copy of the run's ensemble learned

    assert_refused(*whatif, "--ensembles", "2x0x16", named="'2x0x16'")


ACHIEVER_WHATIF = FITNESS_MAP.with_name("achiever_whatif.py")
EVAL_DISTANCES = FITNESS_MAP.with_name("eval_distances.py")


@pytest.mark.slow
def test_achiever_whatif_starts_from_the_runs_reach_and_trains_a_copy(trained_run):
    """benchmarks/achiever_whatif.py on a real run: before training, each arm's reach is the
    checkpoint's own (eval_distances.py --rings, pooled into bands); then the copy learns (its
    losses are reported) while the run directory stays as it was; a malformed arm is refused."""
    logdir, *_ = trained_run
    before = {p: p.read_bytes() for p in sorted(logdir.rglob("*")) if p.is_file()}
    rows = script_lines(str(EVAL_DISTANCES), str(logdir), "--rings")
    whatif = [str(ACHIEVER_WHATIF), str(logdir), "--replay", str(logdir)]
    small = ["--pool", "8", "--td-negative-factor", "0.5", "--imagined", "1"]
    lines = script_lines(
        *whatif, "--arms", "4x20", "4x0", "--updates", "2", "--report-every", "1", *small
    )
    assert [(x["arm"], x["updates"]) for x in lines] == [
        (name, step) for name in ("4x20", "4x200") for step in (0, 1, 2)
    ]
    goals = sum(r["goals"] for r in rows)
    hits = sum(r["success_same_cell_mean"] * r["goals"] for r in rows)
    for start in (lines[0], lines[3]):
        assert start["same_cell_success_every_cell"] == pytest.approx(hits / goals, abs=1e-3)
        assert start["actor_loss"] is None and start["cpu_s_per_update"] is None
    assert all(x["td_loss"] > 0 and x["cpu_s_per_update"] > 0 for x in lines if x["updates"])
    for x in lines:
        bands = x["success_by_band"].keys()
        assert (
            x["temporal_distance_by_band"].keys() == x["imagined_success_by_band"].keys() == bands
        )
        assert all(0 <= v <= 1 for v in x["imagined_success_by_band"].values())
    assert {x["td_negative_factor"] for x in lines} == {0.5}  # as asked, not the run's
    after = {p: p.read_bytes() for p in sorted(logdir.rglob("*")) if p.is_file()}
    assert after == before, "the what-if wrote into the run directory"

    assert_refused(*whatif, "--arms", "0x20", named="'0x20'")


OPEN_LOOP_REACH = FITNESS_MAP.with_name("open_loop_reach.py")


@pytest.mark.slow
def test_open_loop_reach_covers_every_cell_once(trained_run):
    """benchmarks/open_loop_reach.py on a real run: one line per band of maze distance, the
    bands' goals adding up to the maze's reachable cells, shares in [0, 1]."""
    logdir, *_ = trained_run
    lines = script_lines(str(OPEN_LOOP_REACH), str(logdir))
    assert sum(x["goals"] for x in lines) == 100 and lines[0]["cells_from_start"] == "0-2"
    for x in lines:
        shares = [x["real_success"], x["predicted_success"]]
        if x["real_failures_predicted_as_successes"] is not None:
            shares.append(x["real_failures_predicted_as_successes"])
        assert all(0 <= v <= 1 for v in shares) and x["final_position_error"] >= 0
        walls = x["predicted_paths_through_walls"], x["predicted_paths_through_walls_within_it"]
        assert 0 <= walls[1] <= walls[0] <= 1 and x["posterior_position_error"] >= 0
        assert set(x["position_error_by_horizon"]) <= {"1", "5", "10", "15", "25"}


WORLD_MODEL_WHATIF = FITNESS_MAP.with_name("world_model_whatif.py")
WHATIF_OPTIONS = ("--free-nats", "0.5", "--fresh", "paper")


@pytest.mark.slow
def test_world_model_whatif_trains_copies_on_fixed_episodes(trained_run):
    """benchmarks/world_model_whatif.py on a real run: every arm starts from the same model (here
    fresh, of the original's sizes: identical 0-update lines), the episodes it predicts stay
    fixed, the copies learn (losses reported) and the run directory stays as it was; a malformed
    arm is refused."""
    logdir, *_ = trained_run
    before = {p: p.read_bytes() for p in sorted(logdir.rglob("*")) if p.is_file()}
    whatif = [str(WORLD_MODEL_WHATIF), str(logdir), "--replay", str(logdir)]
    lines = script_lines(
        *whatif, "--arms", "2x1", "3x2", "--updates", "2", "--report-every", "1", *WHATIF_OPTIONS
    )
    assert [(x["arm"], x["updates"]) for x in lines] == [
        (name, step) for name in ("2x1", "3x2") for step in (0, 1, 2)
    ]
    skip = ("arm", "cpu_s_per_update", "wm/loss", "wm/recon", "wm/kl")
    assert {k: v for k, v in lines[0].items() if k not in skip} == {
        k: v for k, v in lines[3].items() if k not in skip
    }
    assert len({json.dumps(x["real_success_by_band"]) for x in lines}) == 1
    assert {x["free_nats"] for x in lines} == {0.5}  # as asked, not the run's
    paper = {"deter": 200, "stoch": 50, "hidden": 200, "units": 400}  # not the debug run's
    assert all(x["model_sizes"] == paper for x in lines)
    assert {x["world_model"] for x in lines} == {"fresh, paper sizes"}
    for x in lines:
        walls = x["paths_through_walls_within_horizon"], x["paths_through_walls"]
        assert 0 <= walls[0] <= walls[1] <= 1
        if x["updates"]:
            assert x["wm/loss"] > 0 and x["cpu_s_per_update"] > 0
        else:
            assert x["wm/loss"] is None and x["cpu_s_per_update"] is None
    after = {p: p.read_bytes() for p in sorted(logdir.rglob("*")) if p.is_file()}
    assert after == before, "the what-if wrote into the run directory"

    assert_refused(*whatif, "--arms", "0x1", named="'0x1'")
    assert_refused(*whatif, "--updates", "2", "--report-every", "3", named="--report-every 3")


def test_wall_crossings_count_a_path_through_a_wall_not_noise_along_it(monkeypatch):
    """Known answers on the shipped maze: a random-action path of the real dynamics never goes
    through a wall; a path jumping across a blocked boundary does once it is deep in the far
    cell; jitter of 0.1 across that boundary does not count."""
    from peg.envs.pointmaze import PointMazeCore, bfs_distances, load_layout

    monkeypatch.syspath_prepend(str(OPEN_LOOP_REACH.parent))
    from open_loop_reach import cell_changes_through_walls, cell_distances

    maze = load_layout()
    between = cell_distances(maze)
    assert (between[maze.start_cell] == bfs_distances(maze, maze.start_cell)).all()
    assert (between == between.transpose(2, 3, 0, 1)).all()  # symmetric
    core, rng = PointMazeCore(maze), np.random.default_rng(0)
    pos = np.zeros((64, 2))
    paths = [pos]
    for _ in range(200):
        pos = core.step(pos, rng.uniform(-0.95, 0.95, pos.shape), rng)
        paths.append(pos)
    paths = np.stack(paths, 1)
    assert len({tuple(c) for c in maze.cell_of(paths).reshape(-1, 2)}) > 20  # it went places
    assert all(cell_changes_through_walls(maze, between, path) == 0 for path in paths)

    # A blocked boundary between two neighbouring open cells: x = i - 0.5 in row y.
    i, y = next(
        (i + 1, y)
        for i, y in np.argwhere(maze.vwall[1:-1])
        if bfs_distances(maze, (i, y))[i + 1, y] > 1
    )
    left, right = np.array([i - 1.0, y]), np.array([i, y], float)
    jitter = np.array([left, [i - 0.45, y], [i - 0.55, y], [i - 0.45, y], left])
    assert cell_changes_through_walls(maze, between, jitter) == 0
    assert cell_changes_through_walls(maze, between, np.array([left, [i - 0.45, y], right])) == 1
    assert cell_changes_through_walls(maze, between, np.array([left, right, left])) == 2


def load_fitness_map(monkeypatch):
    """benchmarks/fitness_map.py as a module."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("fitness_map", FITNESS_MAP)
    probe = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "fitness_map", probe)  # its dataclass looks it up there
    spec.loader.exec_module(probe)
    return probe


def test_fitness_map_imagination_and_reward_measures_have_known_answers(monkeypatch):
    """Nearest distances, group means, which imagined states lie in never-visited cells (the
    last state has no reward), and the real-state reward against visits: a reward that falls
    with the visits of each state's cell correlates -1 and ranks the quarters in order, which
    fails if states and their cells are paired across the (B, T) / (T, B) layouts wrongly."""
    from types import SimpleNamespace

    import torch

    from peg.envs.pointmaze import load_layout
    from peg.models.rssm import State

    probe = load_fitness_map(monkeypatch)
    near = probe.nearest_distances(
        torch.tensor([[0.0, 0.0], [3.0, 4.0]]), torch.tensor([[0.0, 1.0], [3.0, 0.0]])
    )
    assert near.tolist() == [1.0, 4.0]
    new = np.array([False, True, False, True])
    assert probe.split_mean(np.array([1.0, 2.0, 3.0, 4.0]), new, 3, ("x_seen", "x_new")) == {
        "x_seen": 2.0,
        "x_new": 3.0,
    }
    assert probe.split_mean(np.ones(2), np.zeros(2, bool), 3)["unvisited_cells"] is None

    maze = load_layout(None)
    visits = np.zeros((10, 10), np.int64)
    visits[0, 0] = 5
    positions = np.array(
        [[[0.0, 0.0], [0.1, 0.0]], [[0.0, 0.2], [5.0, 5.0]], [[9.0, 9.0], [9.0, 9.0]]]
    )
    mask = probe.imagined_in_unvisited(
        SimpleNamespace(maze=maze, visits=visits), [(None, None, positions)]
    )
    assert mask.tolist() == [[[False, False], [False, True]]]  # (samples, H, N); state 2 dropped

    batch, time = 2, 4
    cells = np.array([[i, j] for i in range(batch) for j in range(time)]).reshape(batch, time, 2)
    counts = np.zeros((10, 10), np.int64)
    counts[cells[..., 0], cells[..., 1]] = 1 + np.arange(batch * time).reshape(batch, time)
    sample = {"state": cells.astype(np.float64), "action": np.zeros((batch, time, 2), np.float32)}
    reward = -torch.as_tensor(counts[cells[..., 0], cells[..., 1]], dtype=torch.float32).T
    post = State(torch.zeros(time, batch, 1), reward[..., None])  # time first, reward = -visits
    stub = SimpleNamespace(reward=lambda stoch, deter, into: deter[..., 0])
    out = probe.real_rewards(stub, post, sample, maze, counts)
    assert out["states"] == batch * time and out["spearman_with_cell_visits"] == -1.0
    assert [q["visits"] for q in out["by_visits_quarter"]] == [[1, 2], [3, 4], [5, 6], [7, 8]]
    assert [q["reward"] for q in out["by_visits_quarter"]] == [-1.5, -3.5, -5.5, -7.5]


def test_fitness_map_measures_have_known_answers(monkeypatch):
    """A quadratic in (x, y) is all smooth, a checkerboard (cells split by walls) almost not; a
    move through a wall counts, along either axis, unless it ends within a quarter cell of it."""
    from peg.envs.pointmaze import PointMazeCore, load_layout

    probe = load_fitness_map(monkeypatch)
    cells = np.argwhere(np.ones((10, 10), bool)).astype(float)
    x, y = cells.T
    assert probe.smooth_share(cells, 3 + x - 0.5 * y * y + 0.1 * x * y) == pytest.approx(1.0)
    assert probe.smooth_share(cells, (x + y) % 2) < 0.05

    maze = load_layout(None)
    core = PointMazeCore(maze)
    for axis in (np.array([1.0, 0.0]), np.array([0.0, 1.0])):
        inner = np.argwhere(np.ones((10, 10), bool)).astype(float)
        inner = inner[inner @ axis < 9]  # a neighbour along the axis
        walled = core.crossings(inner, np.tile(0.6 * axis, (len(inner), 1))).blocked.any(1)
        wall, open_ = inner[walled][0], inner[~walled][0]  # a wall ahead, and none
        paths = np.stack(
            [
                [wall + 0.2 * axis, wall + 0.8 * axis],  # through the wall, both ends clear
                [open_ + 0.2 * axis, open_ + 0.8 * axis],  # the same move without a wall
                [wall + 0.4 * axis, wall + 0.6 * axis],  # across the line, within the margin
                [wall, wall + axis],  # a jump of a whole cell
            ],
            1,
        )
        through, jumped = probe.wall_crossings(core, maze, paths)
        assert through[0].tolist() == [True, False, False, False], axis
        assert jumped[0].tolist() == [False, False, False, True], axis


def test_envs_lists_every_environment():
    from peg.envs.registry import describe_envs

    out = peg("envs")
    assert out.returncode == 0, out.stderr
    # The table's rows (between its box-drawing rules), one per registered env, in order.
    rows = [[c.strip() for c in ln.split("│")[1:-1]] for ln in out.stdout.splitlines()]
    rows = [r for r in rows if r]
    want = describe_envs()
    assert len(want) >= 7
    assert [r[0] for r in rows] == [e["name"] for e in want]
    for row, env in zip(rows, want, strict=True):
        assert row[2] == env["action_space"] and row[3] == str(env["episode_length"]), row

"""The results index (docs/results/README.md) and the reproduction table: the committed tables
are what the generator makes of the committed data, and a measured row lands in both."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from peg.cli import main
from peg.report import index
from peg.report.published import PUBLISHED
from peg.report.reproduction import COLUMNS, paper_at, paper_final, read_rows
from peg.run.rundir import REVISION, REVISIONS

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "docs" / "results"


def _copy_results(tmp: Path) -> tuple[Path, Path]:
    """A copy of the results folder's data and pages and of the README, in `tmp`."""
    results = tmp / "docs" / "results"
    results.mkdir(parents=True)
    for name in ("README.md", "reproduction.csv", *(p.name for p in RESULTS.glob("*.md"))):
        shutil.copyfile(RESULTS / name, results / name)
    shutil.copytree(RESULTS / "raw", results / "raw")
    shutil.copyfile(ROOT / "README.md", tmp / "README.md")
    return results, tmp / "README.md"


def _peg(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "peg.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )


def test_committed_index_and_readme_tables_are_regenerated_exactly(tmp_path):
    results, readme = _copy_results(tmp_path)
    for page in (results / "README.md", readme):  # a stale table is overwritten, not kept
        text = page.read_text()
        begin = index.BEGIN.format(command=index.COMMAND)
        head, rest = text.split(begin, 1)
        page.write_text(f"{head}{begin}\n| stale |\n{index.END}{rest.split(index.END, 1)[1]}")
    done = _peg("report", "--index", "docs/results", "--readme", "README.md", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert (results / "README.md").read_text() == (RESULTS / "README.md").read_text(), (
        f"docs/results/README.md is stale: run `{index.COMMAND}`"
    )
    assert readme.read_text() == (ROOT / "README.md").read_text(), (
        f"README.md's results table is stale: run `{index.COMMAND}`"
    )


def test_the_campaign_table_on_pointmaze_md_is_regenerated_exactly(tmp_path):
    page = tmp_path / "pointmaze.md"
    shutil.copyfile(RESULTS / "pointmaze.md", page)
    campaign = RESULTS / "raw" / "issue24-campaign"
    script = [sys.executable, str(ROOT / "benchmarks" / "campaign_table.py"), str(campaign)]
    done = subprocess.run(
        [*script, "--page", str(page), "--csv", str(RESULTS / "reproduction.csv")],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    assert page.read_text() == (RESULTS / "pointmaze.md").read_text(), (
        "docs/results/pointmaze.md's campaign table is stale: run scripts/campaign.sh save"
    )


def test_paper_rows_match_the_published_finals():
    rows = read_rows(RESULTS / "reproduction.csv")
    assert all(r["episodes_per_goal"] == "1" for r in rows if r["source"] == "paper")
    step, finals = PUBLISHED["pointmaze"]
    for method in ("peg", "mega", "p2e"):
        assert paper_final(rows, "pointmaze", method) == (step, finals[method])


def test_paper_curve_between_and_before_its_points():
    rows = read_rows(RESULTS / "reproduction.csv")
    assert paper_at(rows, "pointmaze", "peg", 15_000) == 0.0  # before 5e4, whose value is 0
    assert paper_at(rows, "pointmaze", "peg", 225_000) == pytest.approx(0.12)
    assert paper_at(rows, "pointmaze", "peg", 400_000) == pytest.approx(0.96)
    assert paper_at(rows, "pointmaze", "p2e", 100_000) is None  # its first point is 0.23
    assert paper_at(rows, "pointmaze", "peg", 700_000) is None
    assert paper_at(rows, "walker", "peg", 100_000) is None


@pytest.mark.parametrize(
    ("ours", "then", "final", "words"),
    [
        (0.99, 0.40, 1.00, "reproduced"),
        (0.24, 0.00, 1.00, "ahead of the published curve at equal steps"),
        (
            0.01,
            0.00,
            1.00,
            "level with the published curve, both near 0 (below 0.1) at this budget",
        ),
        (
            0.09,
            0.04,
            1.00,
            "level with the published curve, both near 0 (below 0.1) at this budget",
        ),
        (0.12, 0.04, 1.00, "ahead of the published curve at equal steps"),
        (0.41, 0.40, 1.00, "on the published curve at equal steps"),
        (0.10, 0.40, 1.00, "behind the published curve at equal steps; see the diagnosis"),
        (0.00, None, 0.24, "not reached; no published point at this budget"),
        (0.00, None, None, "no published number"),
        (None, 0.0, 1.00, "no evaluation yet"),
    ],
)
def test_status_words(ours, then, final, words):
    assert index.status(ours, then, final) == words
    assert index.status(ours, then, final, REVISION) == words
    assert index.status(ours, then, final, REVISION - 1) == index.old_code(REVISION - 1)


def test_evaluations_with_fewer_episodes_than_the_protocol_are_not_compared():
    words = index.status(0.18, 0.0, 1.0, REVISION, episodes=1)
    assert words.startswith("not compared") and "5 episodes per goal" in words
    one, five = index.Measure(0.18, 1, 20_000), index.Measure(0.05, 5, 25_000)
    assert index._best([one, five]) == five  # a protocol evaluation wins over a noisier higher one
    assert index._best([one]) == one


def _set_revision(config: Path, revision: int) -> None:
    """Make a saved config.yaml name `revision` (replacing the one it names, if any)."""
    lines = [ln for ln in config.read_text().splitlines() if not ln.startswith("revision:")]
    config.write_text("\n".join([f"revision: {revision}", *lines]) + "\n")


def test_rows_of_older_revisions_are_not_compared_and_say_what_changed(tmp_path):
    results, _ = _copy_results(tmp_path)
    # the run holding revision 1's best Point Maze PEG success (0.24 at 33,800), as if current
    _set_revision(results / "raw" / "pm-cpu-c" / "config.yaml", REVISION)
    lines = index.render(results).splitlines()
    old = next(ln for ln in lines if ln.startswith("| `pointmaze` | peg | rev 1 |"))
    now = next(ln for ln in lines if ln.startswith(f"| `pointmaze` | peg | rev {REVISION} |"))
    assert "| 0.24 (5 ep., 33,800) | 0.00 |" in now
    assert "| ahead of the published curve at equal steps |" in now
    assert f"| {index.old_code(1)} |" in old and "ahead of" not in old
    assert "old code (revision 1)" in index.old_code(1)
    for r in range(2, REVISION + 1):  # each change since revision 1, from rundir's one text
        assert f"- revision {r}: {REVISIONS[r]}" in lines

    for config in (results / "raw").rglob("config.yaml"):  # every run current: no note
        _set_revision(config, REVISION)
    table = index.render(results)
    assert "old code" not in table and "revision 2:" not in table


def test_distance_table_bands_real_and_imagined_success_by_maze_distance(tmp_path, monkeypatch):
    """Known answer: every cell's success pooled into bands of 3 cells of maze distance, the
    rings weighted by their cells, and the evaluation goals counted per band."""
    import numpy as np

    from peg.envs.pointmaze import EVAL_GOALS, bfs_distances, load_layout

    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import campaign_table

    maze = load_layout()
    dist = bfs_distances(maze, maze.start_cell)
    run = tmp_path / "pointmaze-peg-s0"
    run.mkdir()
    (run / "config.yaml").write_text("env: pointmaze\n")
    cells = [
        [float(x), float(y), int(dist[x, y]), float(dist[x, y] == 1), 2.0 * dist[x, y]]
        for x, y in np.ndindex(10, 10)
    ]
    columns = ["x", "y", "cells_from_start", "imagined_end_in_goal_cell"]
    columns.append("temporal_distance_from_start")
    probe = {"env_steps": 101_400, "per_cell": {"columns": columns, "rows": cells}}
    (run / "fitness_100000.json").write_text(json.dumps(probe))
    rings = [
        {
            "cells_from_start": d,
            "goals": int((dist == d).sum()),
            "success_same_cell_mean": float(d < 2),
        }
        for d in range(int(dist.max()) + 1)
    ]
    (run / "rings_100000.jsonl").write_text("\n".join(map(json.dumps, rings)) + "\n")
    head, _, row = campaign_table.distance_table(tmp_path).splitlines()
    goals = [int(dist[int(x), int(y)]) // 3 for x, y in EVAL_GOALS]
    assert head.split(" | ")[1] == f"0-2 cells ({goals.count(0)} goal{'s' * (goals.count(0) != 1)})"
    first = row.split(" | ")[1]  # cells 0, 1, 2 from the start: rings say 0 and 1 succeed
    n = [int((dist == d).sum()) for d in range(3)]
    imagined = n[1] / sum(n)
    steps = 2.0 * (n[1] + 2 * n[2]) / sum(n)
    assert first == f"{(n[0] + n[1]) / sum(n):.2f} / {imagined:.2f} / {steps:.1f}"
    assert row.split(" | ")[0] == "| peg-s0, 100,000 (101,400)"
    assert all(cell.strip(" |").startswith("0.00 / 0.00 / ") for cell in row.split(" | ")[2:])


def test_world_model_table_pools_walls_over_cells_and_shows_each_band(tmp_path, monkeypatch):
    """Known answer: the share through walls over every cell weighted by the bands' goals, each
    band's share beside its error at the imagination horizon ('-' where none lasts that long),
    rows by milestone with PEG first."""
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import campaign_table

    def band(label, goals, walls, error, posterior):
        return {
            "env_steps": 52_000,
            "cells_from_start": label,
            "goals": goals,
            "imagination_horizon": 15,
            "predicted_paths_through_walls_within_it": walls,
            "position_error_by_horizon": {"1": 0.1} | ({"15": error} if error else {}),
            "posterior_position_error": posterior,
        }

    for name in ("pointmaze-novelty-s0", "pointmaze-peg-s0"):
        run = tmp_path / name
        run.mkdir()
        (run / "config.yaml").write_text("env: pointmaze\n")
        lines = [band("0-2", 1, 0.0, None, 0.1), band("3-5", 3, 0.5, 1.25, 0.3)]
        (run / "open_loop_reach_50000.jsonl").write_text("\n".join(map(json.dumps, lines)))
    head, _, peg, novelty = campaign_table.world_model_table(tmp_path).splitlines()
    assert head.split(" | ")[1:] == ["every cell", "0-2 cells", "3-5 cells", "decoder error |"]
    assert peg.split(" | ") == [
        "| peg-s0, 50,000 (52,000)",
        f"{1.5 / 4:.2f}",
        "0.00 / -",
        "0.50 / 1.25",
        "0.25 |",
    ]
    assert novelty.startswith("| novelty-s0, 50,000 (52,000) | ")


def test_readme_table_is_each_milestone_of_reproduction_csv_beside_the_published_curves(tmp_path):
    """Known answer: our rows go to the milestone they were measured past (the first there),
    one column per method and seed, PEG first; the paper's values at the milestone beside them."""
    rows = [
        ("pointmaze", "peg", "mean", 50_000, "0.00", "1", "paper"),
        ("pointmaze", "peg", "mean", 150_000, "0.40", "1", "paper"),
        ("pointmaze", "mega", "mean", 100_000, "0.10", "1", "paper"),
        ("pointmaze", "novelty", "0", 52_000, "0.1636", "5", "peg"),
        ("pointmaze", "peg", "0", 101_400, "0.3273", "5", "peg"),
        ("pointmaze", "peg", "0", 52_000, "0.0727", "5", "peg"),
        ("pointmaze", "peg", "0", 60_000, "0.9", "5", "peg"),  # a second row past 5e4: not shown
        ("pointmaze", "peg", "1", 100_000, "0.5", "2", "peg"),
    ]
    with (tmp_path / "reproduction.csv").open("w") as f:
        f.write(",".join(COLUMNS) + "\n")
        f.writelines(",".join(map(str, r)) + ",abc1234,cpu\n" for r in rows)
    tables, note = index.render_readme(tmp_path, prefix="docs/results/").split("\n\n*")
    assert tables.splitlines() == [
        "| env | env steps | peg, seed 0 | peg, seed 1 | novelty, seed 0 | published PEG "
        "| published MEGA |",
        "|---|---|---|---|---|---|---|",
        "| `pointmaze` | 50,000 | 0.07 (52,000) | - | 0.16 (52,000) | 0.00 | - |",
        "| `pointmaze` | 100,000 | 0.33 (101,400) | 0.50 (2 ep., 100,000) | - | 0.20 | 0.10 |",
    ]
    assert "[reproduction.csv](docs/results/reproduction.csv)" in note


def test_bad_reproduction_tables_and_missing_blocks_are_one_line_errors(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("env,method\npointmaze,peg\n")
    wrong = tmp_path / "wrong.csv"
    wrong.write_text(",".join(COLUMNS) + "\npointmaze,peg,0,many,0.5,5,peg,,\n")
    (tmp_path / "README.md").write_text("no block\n")
    cases = [
        (["--reproduction", str(bad), "--out", str(tmp_path)], "header is ['env', 'method']"),
        (["--reproduction", str(wrong), "--out", str(tmp_path)], "wrong.csv:2: env_steps"),
        (["--reproduction", str(tmp_path / "none.csv"), "--out", str(tmp_path)], "not a file"),
        (["--reproduction", str(bad)], "--reproduction needs --out DIR"),
        (["--index", str(tmp_path)], "has no generated results block"),
        (["--readme", "README.md"], "--readme needs --index RESULTS_DIR"),
        ([], "needs run directories, --index or --reproduction"),
    ]
    for args, message in cases:
        assert main(["report", *args]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err


@pytest.mark.slow
def test_a_measured_row_of_a_debug_run_lands_in_the_table_index_and_figure(tmp_path):
    run = tmp_path / "run"
    done = _peg(
        "train", "--preset", "debug", "--steps", "300", "--logdir", str(run), "--no-progress",
        cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    results, _ = _copy_results(tmp_path)
    table = results / "reproduction.csv"
    before = table.read_text()
    row_cmd = [sys.executable, str(ROOT / "benchmarks" / "reproduction_row.py"), str(run)]
    added = subprocess.run(
        [*row_cmd, "--episodes", "2", "--csv", str(table)], capture_output=True, text=True
    )
    assert added.returncode == 0, added.stderr
    assert table.read_text().startswith(before)  # appended, nothing rewritten
    row = list(csv.DictReader(table.open()))[-1]
    assert row == json.loads(added.stdout)
    assert (row["env"], row["method"], row["seed"], row["source"]) == (
        "pointmaze",
        "peg",
        "0",
        "peg",
    )
    assert (row["env_steps"], row["episodes_per_goal"]) == ("300", "2")
    assert 0.0 <= float(row["success_mean"]) <= 1.0
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True)
    assert row["commit"] == commit.stdout.decode().strip() and row["machine"]
    bad = subprocess.run([*row_cmd, "--episodes", "0"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--episodes must be a positive integer" in bad.stderr

    # The campaign's watcher: one row per milestone, measured on a kept copy of the checkpoint.
    watched = tmp_path / "watched.csv"
    watched.write_text(before)
    watch = [sys.executable, str(ROOT / "benchmarks" / "reproduction_watch.py"), str(run)]
    watch += ["--every", "200", "--episodes", "1", "--csv", str(watched), "--poll", "0"]
    watch += ["--results", str(results), "--readme", str(tmp_path / "README.md")]
    watch += ["--keep", str(tmp_path / "kept")]
    for _ in range(2):  # the second pass finds the milestone's row and adds nothing
        done = subprocess.run(watch, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(watched.open()))
    assert len(rows) == len(before.splitlines()) and rows[-1]["env_steps"] == "300"
    assert [p.name for p in (tmp_path / "kept").iterdir()] == ["run-200"]  # no copy left over
    kept = tmp_path / "kept" / "run-200"
    ckpt = sorted((run / "checkpoints").glob("ckpt-*.pt"))[-1]
    assert (kept / "checkpoints" / ckpt.name).read_bytes() == ckpt.read_bytes()
    assert (kept / "config.yaml").read_bytes() == (run / "config.yaml").read_bytes()
    rings = [json.loads(line) for line in (kept / "rings.jsonl").read_text().splitlines()]
    assert rings[0]["cells_from_start"] == 0 and all(r["env_steps"] == 300 for r in rings)

    done = _peg("report", "--index", "docs/results", "--reproduction", str(table), "--out",
                "fig", cwd=tmp_path)  # fmt: skip
    assert done.returncode == 0, done.stderr
    lines = (results / "README.md").read_text().splitlines()
    ours = [ln for ln in lines if f"| {row['commit']}, reproduction.csv |" in ln]
    assert len(ours) == 1 and "| 300 |" in ours[0] and "(2 ep., 300)" in ours[0], ours
    assert "not compared: no evaluation with 5 episodes per goal" in ours[0]  # 2 per goal here
    assert (tmp_path / "fig" / "reproduction_pointmaze.png").stat().st_size > 5_000


def test_stop_rule_from_coverage_and_reach_at_two_milestones(tmp_path):
    """benchmarks/stop_rule.py: stop only when coverage is not 5 cells ahead of random actions
    and the reach has not grown between the two steps."""
    at = {"100000": 0.55, "200000": 0.65}
    # novelty-s0: exactly 5 cells ahead (0.70 - 0.65 < 0.05 in floating point)
    # coverage at 2e5; (farthest ring reached, success over every cell) at 1e5 and at 2e5
    runs = {
        "peg-s0": (0.66, (3, 0.5), (3, 0.5)),
        "novelty-s0": (0.70, (3, 0.5), (3, 0.5)),
        "other-s0": (0.60, (2, 0.5), (4, 0.5)),
        "cells-s0": (0.60, (3, 0.3), (3, 0.5)),
    }
    coverage = [{"run": "random actions", "coverage_at": at}]
    for name, (cells, then, now) in runs.items():
        coverage.append({"run": name, "coverage_at": {"100000": 0.5, "200000": cells}})
        for step, (reached, success) in (("100000", then), ("200000", now)):
            rings = [
                {"cells_from_start": d, "goals": 2, "success_strict_mean": success}
                | {"success_same_cell_mean": 1.0 if d <= reached else 0.0}
                for d in range(8)
            ]
            folder = tmp_path / f"pointmaze-{name}"
            folder.mkdir(exist_ok=True)
            (folder / f"rings_{step}.jsonl").write_text(
                "".join(json.dumps(r) + "\n" for r in rings)
            )
    (tmp_path / "coverage.json").write_text(json.dumps(coverage))
    done = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "stop_rule.py"), str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    rows = {line.split(" | ")[0].strip("| "): line for line in done.stdout.splitlines()[2:]}
    assert "| 50 / 66 | 55 / 65 | 3 (0.50) / 3 (0.50) | stop and diagnose" in rows["peg-s0"]
    assert "go on (coverage clearly ahead of random)" in rows["novelty-s0"]
    assert "go on (reach grown)" in rows["other-s0"]
    assert "| 3 (0.30) / 3 (0.50) | go on (reach grown)" in rows["cells-s0"]

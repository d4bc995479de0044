"""`peg report`: the HTML report of the smoke sweep and of plain runs, opened in headless
Chromium; the statistics under its curves and tables."""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from peg.cli import main
from peg.report.curves import over_seeds
from peg.report.stats import aggregate
from sweepkit import peg, smoke_sweep

CHROMIUM_FLAGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


class _Page(HTMLParser):
    """The image sources, anchors and table rows of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.images: list[str] = []
        self.ids: set[str] = set()
        self.links: list[str] = []
        self.rows: list[list[str]] = []
        self._cell: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "img":
            self.images.append(attrs["src"])
        if "id" in attrs:
            self.ids.add(attrs["id"])
        if tag == "a":
            self.links.append(attrs["href"])
        if tag == "tr":
            self.rows.append([])
        if tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.rows[-1].append("".join(self._cell).strip())
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def parse(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text())
    return page


def tree_digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def sweep_report(tmp_path_factory):
    sweep = smoke_sweep(tmp_path_factory)
    assert sweep.first.returncode == 0, sweep.first.stderr
    out = tmp_path_factory.mktemp("report")
    before = tree_digest(sweep.dir)
    result = peg("report", sweep.dir, "--out", out)
    assert result.returncode == 0, result.stderr
    assert tree_digest(sweep.dir) == before  # the report only reads the runs
    return sweep, out / "report.html"


# ---------------------------------------------------------------------------- statistics
def test_one_seed_has_no_interval_and_more_seeds_bracket_the_mean():
    one = aggregate(np.array([[0.2, 0.4]]))
    assert one.low is None and one.point.tolist() == [0.2, 0.4] and one.statistic == "mean"
    two = aggregate(np.array([[0.0, 0.5], [1.0, 0.5]]))
    assert two.statistic == "mean" and two.point.tolist() == [0.5, 0.5]
    assert two.low[0] == 0.0 and two.high[0] == 1.0  # resamples of {0, 1}: 0, 0.5 or 1
    assert two.low[1] == two.high[1] == 0.5  # equal seeds: a zero-width interval


def test_four_seeds_and_more_use_the_interquartile_mean():
    est = aggregate(np.array([0.0, 0.4, 0.6, 0.6, 0.4, 1.0, 0.5, 0.5]))
    assert est.statistic == "IQM" and est.point == pytest.approx(0.5)
    assert est.low <= 0.5 <= est.high and est.high - est.low < 0.5


def test_seed_curves_meet_on_one_grid_up_to_the_shortest():
    a = {"steps": [100, 300], "success_mean": [0.0, 1.0]}
    b = {"steps": [200, 400, 600], "success_mean": [0.5, 0.5, 0.0]}
    grid, values = over_seeds([a, b], "steps", "success_mean")
    assert grid.tolist() == [100, 200, 300]
    assert values.tolist() == [[0.0, 0.5, 1.0], [0.5, 0.5, 0.5]]
    assert over_seeds([a, {"steps": [], "success_mean": []}], "steps", "success_mean") is None


# ------------------------------------------------------------------------------ the report
@pytest.mark.slow
def test_report_of_a_sweep_has_its_figures_tables_and_runs(sweep_report):
    sweep, report = sweep_report
    page = parse(report)
    assert page.images, "no figures"
    for src in page.images:
        image = report.parent / src
        assert image.is_file() and image.stat().st_size > 1000, src
        assert image.read_bytes()[:4] in (b"\x89PNG", b"GIF8"), src
    assert {"success_pointmaze.png", "success_per_goal_pointmaze.png"} <= set(page.images)
    trials = json.loads((sweep.dir / "sweep.json").read_text())["trials"]
    goal_maps = [s for s in page.images if s.endswith("goal_map.png")]
    assert len(goal_maps) == sum((sweep.dir / r["logdir"]).is_dir() for r in trials)
    # Final-success table: one row per setting (method) of the trials that ran, the seeds
    # counted, published numbers beside.
    ran = [t for t in trials if (sweep.dir / t["logdir"]).is_dir()]
    seeds = {
        m: sum(t["cell"]["method"] == m for t in ran) for m in {t["cell"]["method"] for t in ran}
    }
    header = next(r for r in page.rows if r and r[0] == "setting")
    table = page.rows[page.rows.index(header) + 1 :][: len(seeds)]
    assert {r[0]: int(r[1]) for r in table} == seeds
    assert all("[" in r[4] for r in table if r[1] != "1")
    published = {r[0]: r[5] for r in table}
    assert published["peg"] == "1.00 at 6e5 (0.96 at 4e5)"
    assert published["novelty"] == "0.98 at 6e5"
    # Sweep table: every trial of sweep.json, best first, each that ran linked to its run's
    # section, a failed one with its error.
    header = next(r for r in page.rows if r and r[0] == "rank")
    rows = page.rows[page.rows.index(header) + 1 :][: len(trials)]
    assert sorted(r[1] for r in rows) == sorted(t["name"] for t in trials)
    finals = [float(r[-1]) for r in rows if r[-1] != "-"]
    assert len(finals) == len(ran) and finals == sorted(finals, reverse=True)
    status = {r[1]: r[-3] for r in rows}
    starts = {r[1]: r[-4] for r in rows}
    hosts = {r[1]: r[-5] for r in rows}
    for t in trials:  # where each trial last started, and how often (sweep.json's attempts)
        assert starts[t["name"]] == (str(len(t["attempts"])) if t["attempts"] else "-")
        assert hosts[t["name"]] == (t["hostname"] or "-")
    for t in trials:
        if t["status"] == "failed":
            assert status[t["name"]] == f"failed: {t['error']}"
    assert len([link for link in page.links if link.startswith("#")]) == len(ran)
    assert all(link.removeprefix("#") in page.ids for link in page.links if link.startswith("#"))
    assert "config.yaml" in report.read_text() and "eval_every: 2" in report.read_text()


@pytest.mark.slow
def test_report_renders_in_headless_chromium(sweep_report):
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium")
    assert chromium, "Debian's chromium is missing: scripts/test.sh installs it"
    _, report = sweep_report
    expected = len(parse(report).images)
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as pw:
        browser = pw.chromium.launch_persistent_context(
            profile, executable_path=chromium, headless=True, args=CHROMIUM_FLAGS
        )
        try:
            page = browser.new_page()
            console, errors, requests = [], [], []
            page.on("console", lambda m: console.append(f"{m.type}: {m.text}"))
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on("request", lambda r: requests.append(r.url))
            page.goto(report.as_uri(), wait_until="load")
            images = page.evaluate(
                "Array.from(document.images).map(i => [i.getAttribute('src'), i.complete, "
                "i.naturalWidth, i.getBoundingClientRect().width])"
            )
            title = page.title()
            headings = page.locator("h2").all_inner_texts()
        finally:
            browser.close()
    assert not errors, errors
    assert not [m for m in console if m.startswith("error")], console
    assert all(url.startswith("file://") for url in requests), requests  # no network
    assert len(images) == expected
    broken = [src for src, complete, width, shown in images if not (complete and width > 0)]
    assert not broken, broken
    assert all(shown > 50 for *_, shown in images)
    assert title == "peg report" and "pointmaze: success" in headings


@pytest.mark.slow
def test_report_of_a_live_run_reads_partial_files_and_changes_nothing(tmp_path_factory):
    sweep = smoke_sweep(tmp_path_factory)
    run = tmp_path_factory.mktemp("live") / "run"
    shutil.copytree(sweep.dir / "trials" / sweep.stopped, run)
    # As while training: a half-written metrics line and an episode file being written.
    with open(run / "metrics.jsonl", "a") as f:
        f.write('{"step": 400, "eval/success_mean": 0.')
    (run / "replay" / "ep-00000099-50.npz.tmp").write_bytes(b"\x00" * 10)
    before = tree_digest(run)
    assert main(["report", str(run)]) == 0
    assert tree_digest(run) == {
        **before,
        **{k: v for k, v in tree_digest(run).items() if k.startswith("report/")},
    }
    page = parse(run / "report" / "report.html")
    assert all((run / "report" / src).is_file() for src in page.images)
    assert (run / "replay" / "ep-00000099-50.npz.tmp").exists()


@pytest.mark.slow
def test_report_draws_missing_figures_of_a_run_when_asked(tmp_path_factory):
    sweep = smoke_sweep(tmp_path_factory)
    run = tmp_path_factory.mktemp("figs") / "run"
    shutil.copytree(sweep.dir / "trials" / sweep.stopped, run)
    out = run.parent / "out"
    assert main(["report", str(run), "--out", str(out)]) == 0
    assert not [s for s in parse(out / "report.html").images if "final_states" in s]
    assert main(["report", str(run), "--out", str(out), "--figures"]) == 0
    images = parse(out / "report.html").images
    for name in ("final_states.png", "open_loop.png", "eval_goal_0.gif"):
        assert [s for s in images if s.endswith(name)], name
        assert (run / "figures" / name).is_file()


def test_bad_report_arguments_are_one_line_errors(tmp_path, capsys):
    cases = [
        ([str(tmp_path / "nope")], "is not a directory"),
        ([str(tmp_path)], "holds no run directory (no config.yaml under it)"),
        ([str(tmp_path), str(tmp_path)], "several directories need --out DIR"),
    ]
    for args, message in cases:
        assert main(["report", *args]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err


def test_goal_maps_of_long_runs_read_evenly_spaced_episodes(tmp_path):
    from peg.replay import Replay
    from peg.report.goal_map import goals_and_reached

    replay = Replay(10_000, tmp_path / "replay")
    for i in range(10):
        replay.add(
            {
                "state": np.full((51, 2), i, np.float32),
                "action": np.zeros((51, 2), np.float32),
                "is_first": np.eye(1, 51, dtype=bool)[0],
                "goal": np.array([9, i], np.float32),
            }
        )
    found = goals_and_reached(tmp_path, max_episodes=4)
    assert found.index.tolist() == [0, 3, 6, 9]
    assert found.goal[:, 1].tolist() == [0, 3, 6, 9]
    assert found.reached[:, 0].tolist() == [0, 3, 6, 9]
    assert len(goals_and_reached(tmp_path).index) == 10


def _fake_run(logdir: Path, seed: int, **fields) -> None:
    """A run directory with a config and two evaluations, without training."""
    import yaml

    from peg import config as config_lib
    from peg.run.logger import Logger

    cfg = config_lib.base_config("pointmaze", ("debug",))
    for key, value in {"seed": seed, "logdir": str(logdir), **fields}.items():
        config_lib._set_field(cfg, key, value)
    logdir.mkdir(parents=True)
    (logdir / "config.yaml").write_text(yaml.safe_dump(config_lib.to_dict(cfg)))
    logger = Logger(logdir, tensorboard=False)
    for step, success in ((100, 0.0), (200, 0.1 * seed)):
        logger.log(step, {"eval/success_mean": success, "time/elapsed": step / 10})
    logger.close()


def test_settings_are_labelled_by_their_sweep_cell_or_what_differs(tmp_path):
    from peg.report.collect import find_runs, group_runs

    sweep = tmp_path / "sweep"
    cells = [
        {"method": "novelty", "novelty.buffer_size": 60},
        {"method": "peg", "planner.kind": "mppi"},
    ]
    rows = []
    for cell in cells:
        for seed in (0, 1):
            name = f"{cell['method']}-{seed}"
            fields = {k: v for k, v in cell.items()}
            _fake_run(sweep / "trials" / name, seed, **fields)
            rows.append({"name": name, "logdir": f"trials/{name}", "cell": cell, "seed": seed})
    error = "planner.kind must be one of ('cem', 'mppi'), got 'grid'"
    failed = {"method": "peg", "planner.kind": "grid"}
    rows.append(
        {"name": "bad-0", "logdir": "trials/bad-0", "cell": failed, "seed": 0}
        | {"status": "failed", "error": error}
    )
    (sweep / "sweep.json").write_text(json.dumps({"trials": rows}))
    _fake_run(tmp_path / "plain" / "a", 0, **{"behavior.horizon": 7})
    _fake_run(tmp_path / "plain" / "b", 0, **{"behavior.horizon": 9})
    groups = group_runs(find_runs([sweep, tmp_path / "plain"]))
    labels = {g.label: len(g.runs) for g in groups}
    # The sweep's settings name only what the sweep file set (not the novelty fields the peg
    # trials share with the default); plain runs name the field that differs.
    assert labels == {
        "novelty [novelty.buffer_size=60]": 2,
        "peg [planner.kind=mppi]": 2,
        "peg [behavior.horizon=7]": 1,
        "peg [behavior.horizon=9]": 1,
    }
    out = tmp_path / "out"
    assert main(["report", str(sweep), str(tmp_path / "plain"), "--out", str(out)]) == 0
    page = parse(out / "report.html")
    header = next(r for r in page.rows if r and r[0] == "setting")
    first = page.rows[page.rows.index(header) + 1]
    assert first[0] == "novelty [novelty.buffer_size=60]" and first[4].startswith("0.050 [")
    # The trial that never ran is listed last in the sweep table, with its error.
    header = next(r for r in page.rows if r and r[0] == "rank")
    trial_rows = page.rows[page.rows.index(header) + 1 :][: len(rows)]
    assert trial_rows[-1][1] == "bad-0"
    assert f"failed: {error}" in trial_rows[-1]
    assert trial_rows[-1][-1] == "-"

"""`peg sweep`: sweep files, trials on a local Ray, resume and skip on rerun, failed trials."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from peg.cli import main, parse_train_config
from peg.run.logger import read_metrics
from peg.sweep_spec import load_spec
from sweepkit import ROOT, peg, smoke_sweep


def _evals(logdir: Path) -> list[int]:
    return [e["step"] for e in read_metrics(logdir / "metrics.jsonl") if "eval/success_mean" in e]


def test_novelty_grid_is_the_papers_grid_against_peg_and_mega():
    spec = load_spec(ROOT / "sweeps" / "novelty_grid.yaml")
    trials = spec.trials()
    assert len(trials) == (3 * 2 * 3 * 3 * 3 + 2) * len(spec.seeds)
    assert len({t.name for t in trials}) == len(trials)
    novelty = [t for t in trials if t.cell["method"] == "novelty"]
    assert {t.cell["novelty.buffer_size"] for t in novelty} == {1000, 10000, 100000}
    assert {t.cell["novelty.generations"] for t in novelty} == {1, 3, 10}
    # A trial's arguments are an ordinary `peg train` command that sets exactly its cell.
    cell = novelty[-1]
    cfg = parse_train_config(cell.train_args(Path("/tmp/x")))
    assert (cfg.novelty.buffer_size, cfg.novelty.full_policy) == (100000, "reset")
    assert (cfg.novelty.candidates, cfg.novelty.neighbors, cfg.novelty.generations) == (10, 10, 10)
    assert (cfg.seed, cfg.steps, cfg.preset, cfg.progress) == (cell.seed, 600000, ("cpu",), False)
    peg_trial = next(t for t in trials if t.cell["method"] == "peg")
    assert parse_train_config(peg_trial.train_args(Path("/tmp/x"))).planner.kind == "mppi"


def test_list_values_booleans_and_none_reach_the_config(tmp_path):
    spec_file = tmp_path / "s.yaml"
    spec_file.write_text(
        "base: {env: pointmaze, preset: [debug], recent-batch: false}\n"
        "grid:\n  planner.init_mean: [[1, 2], null]\n  novelty.add_reached: [true]\n"
        "seeds: 2\n"
    )
    trials = load_spec(spec_file).trials()
    assert [t.seed for t in trials] == [0, 1, 0, 1]
    cfgs = [parse_train_config(t.train_args(tmp_path / t.name)) for t in trials]
    assert [c.planner.init_mean for c in cfgs] == [(1.0, 2.0), (1.0, 2.0), None, None]
    assert all(c.novelty.add_reached and not c.recent_batch for c in cfgs)
    assert cfgs[3].logdir == str(tmp_path / trials[3].name)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("grid: {method: [peg]}\nbogus: 1\n", "unknown key 'bogus'; valid choices: dir, base"),
        ("grid: {novelty.bufer_size: [1]}\n", "unknown config field 'novelty.bufer_size'"),
        ("grid: {buffer_size: [1]}\n", "did you mean novelty.buffer_size"),
        ("base: {seed: 3}\n", "'seed' is set by the sweep"),
        ("seeds: [1, 1]\n", "seeds must be a positive count or a list of distinct integers"),
        ("resources: {tpu: 1}\n", "unknown resource 'tpu'; valid choices: cpu, gpu"),
        ("resources: {cpu: 0}\n", "resources.cpu must be > 0, got 0.0"),
        ("grid: {method: []}\n", "'method' has no values"),
        ("grid: [3]\n", "grid[0] must be a mapping"),
        ("- 1\n", "a sweep file is a mapping"),
        ("base: {env: [\n", "is not valid YAML"),
    ],
)
def test_bad_sweep_files_are_one_line_errors(tmp_path, capsys, text, message):
    spec_file = tmp_path / "bad.yaml"
    spec_file.write_text(text)
    assert main(["sweep", str(spec_file), "--dir", str(tmp_path / "sweep")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and err.startswith("peg: error:") and len(err.splitlines()) == 1
    assert not (tmp_path / "sweep").exists()


def test_missing_sweep_file_and_bad_flags(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "nope.yaml")]) == 2
    assert "cannot read sweep file" in capsys.readouterr().err
    smoke = str(ROOT / "sweeps" / "smoke.yaml")
    assert main(["sweep", smoke, "--cpus-per-trial", "0", "--dir", str(tmp_path / "s")]) == 2
    assert "--cpus-per-trial must be > 0, got 0.0" in capsys.readouterr().err
    assert main(["sweep", smoke, "--num-cpus", "0", "--dir", str(tmp_path / "s")]) == 2
    assert "--num-cpus must be a positive integer, got 0" in capsys.readouterr().err
    assert main(["sweep", smoke, "--address", "127.0.0.1:1", "--dir", str(tmp_path / "s")]) == 2
    assert "cannot reach a Ray cluster at 127.0.0.1:1" in capsys.readouterr().err
    assert main(["sweep", smoke, "--address", "nowhere", "--dir", str(tmp_path / "s")]) == 2
    assert "--address must be HOST:PORT, ray://HOST:PORT or auto, got 'nowhere'" in (
        capsys.readouterr().err
    )
    assert not (tmp_path / "s").exists()


@pytest.mark.slow
def test_smoke_sweep_runs_every_trial_to_its_steps_and_resumes_a_stopped_one(tmp_path_factory):
    sweep = smoke_sweep(tmp_path_factory)
    assert sweep.first.returncode == 0, sweep.first.stdout + sweep.first.stderr
    state = sweep.state_after_first
    names = {t.name for t in load_spec(ROOT / "sweeps" / "smoke.yaml").trials()}
    assert {row["name"] for row in state} == names and len(names) == 4
    assert all(row["status"] == "finished" for row in state)
    for name in names:
        logdir = sweep.dir / "trials" / name
        evals = _evals(logdir)
        assert evals and evals[-1] >= 300, (name, evals)
        assert (logdir / "config.yaml").exists() and list((logdir / "checkpoints").glob("*.pt"))
    # The trial stopped by SIGINT mid-run was resumed: its history is kept and continued, each
    # evaluation once.
    stopped = sweep.dir / "trials" / sweep.stopped
    assert (stopped / "metrics.jsonl").read_bytes().startswith(sweep.stopped_metrics)
    evals = _evals(stopped)
    assert evals == sorted(set(evals)) and evals[-1] >= 300
    assert "steps: 300" in (stopped / "config.yaml").read_text()
    # Each trial ran as a Ray Tune trial.
    assert {p.name for p in (sweep.dir / "ray" / "tune").iterdir() if p.is_dir()} == names
    assert "4 trials: 4 finished" in sweep.first.stdout


@pytest.mark.slow
def test_rerunning_a_finished_sweep_skips_every_trial(tmp_path_factory):
    sweep = smoke_sweep(tmp_path_factory)
    assert sweep.rerun.returncode == 0, sweep.rerun.stderr
    assert "4 trials: 4 skipped" in sweep.rerun.stdout
    assert sweep.rerun_seconds < 15  # no Ray start, no training
    after = {p.parent.name: p.read_bytes() for p in (sweep.dir / "trials").glob("*/metrics.jsonl")}
    assert after == sweep.metrics_before_rerun


@pytest.mark.slow
def test_a_failing_trial_is_reported_and_the_others_finish(tmp_path_factory):
    sweep = smoke_sweep(tmp_path_factory)
    spec = tmp_path_factory.mktemp("failing") / "failing.yaml"
    spec.write_text(
        (ROOT / "sweeps" / "smoke.yaml").read_text().split("grid:")[0] + "grid:\n"
        "  - method: [peg, novelty]\n"  # finished already: skipped
        "  - method: mega\n"  # new: runs beside the failing one
        "  - method: peg\n"
        "    planner.init_mean: [[1, 2, 3]]\n"  # rejected by the env inside its trial
        "  - method: novelty\n"
        "    novelty.buffer_size: [-5]\n"  # rejected before the sweep starts
        "seeds: [0]\n"
    )
    start = time.time()
    out = peg("sweep", spec, "--dir", sweep.dir, "--num-cpus", "2")
    assert out.returncode == 1, out.stdout + out.stderr
    assert time.time() - start < 120
    lines = out.stdout.splitlines()
    assert "5 trials: 2 failed, 1 finished, 2 skipped" in lines
    assert (
        "FAILED method=peg-planner.init_mean=1,2,3-seed=0: peg train exited with code 2: "
        "planner.init_mean has 3 values, the goal space of 'pointmaze' has 2" in lines
    )
    assert (
        "FAILED method=novelty-novelty.buffer_size=-5-seed=0: invalid config: "
        "novelty.buffer_size must be a positive integer, got -5" in lines
    )
    assert _evals(sweep.dir / "trials" / "method=mega-seed=0")[-1] >= 300
    rows = {r["name"]: r for r in json.loads((sweep.dir / "sweep.json").read_text())["trials"]}
    assert rows["method=mega-seed=0"]["status"] == "finished"
    assert "method=peg-seed=1" in rows  # trials of the earlier sweep file stay listed
    assert rows["method=peg-planner.init_mean=1,2,3-seed=0"]["status"] == "failed"
    assert "goal space" in rows["method=peg-planner.init_mean=1,2,3-seed=0"]["error"]
    log = sweep.dir / "logs" / "method=peg-planner.init_mean=1,2,3-seed=0.log"
    assert "planner.init_mean has 3 values" in log.read_text()


@pytest.mark.slow
def test_tensorboard_reads_a_sweep_directory(tmp_path_factory):
    from tensorboard.backend.event_processing.event_multiplexer import EventMultiplexer

    sweep = smoke_sweep(tmp_path_factory)
    mux = EventMultiplexer().AddRunsFromDirectory(str(sweep.dir))
    mux.Reload()
    runs = mux.Runs()
    # One TensorBoard run per trial (Ray writes none of its own), each with the eval curve.
    assert {Path(r).parts[0] for r in runs} == {"trials"}
    assert len(runs) >= 4
    for run, tags in runs.items():
        assert "eval/success_mean" in tags["scalars"], run

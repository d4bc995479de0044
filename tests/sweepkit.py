"""The smoke sweep (sweeps/smoke.yaml) run once per test session, shared by test_sweep.py and
test_report.py: one trial is first started alone and stopped mid-run by SIGINT, then the sweep
runs on a local Ray with two CPUs, then it is rerun."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "sweeps" / "smoke.yaml"
PEG = [sys.executable, "-m", "peg.cli"]


def peg(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*PEG, *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )


@dataclass
class SmokeSweep:
    dir: Path
    stopped: str
    """The trial that was stopped by SIGINT mid-run (after its prefill) before the sweep ran."""
    stopped_metrics: bytes
    """Its metrics.jsonl then."""
    first: subprocess.CompletedProcess
    rerun: subprocess.CompletedProcess
    rerun_seconds: float
    metrics_before_rerun: dict[str, bytes]
    state_after_first: list[dict]
    """sweep.json's trials after the first run (the rerun rewrites it)."""


_CACHE: dict[str, SmokeSweep] = {}


def _stop_mid_run(args: list[str], logdir: Path) -> None:
    """Start a trial's own `peg train` and stop it with SIGINT once its prefill is on disk, while
    it trains (each update slowed by a fault-point pause, so the stop lands mid-run)."""
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "PEG_FAULT_PAUSE": "update:0.5"}
    proc = subprocess.Popen(
        [*PEG, "train", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    deadline = time.time() + 120
    while len(list((logdir / "replay").glob("ep-*.npz"))) < 4:  # the debug prefill: 4 episodes
        assert proc.poll() is None and time.time() < deadline, "the trial ended before its stop"
        time.sleep(0.2)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert re.search(r"stopped by SIGINT at (\d+) env steps", out + err), out + err
    steps = int(re.search(r"stopped by SIGINT at (\d+) env steps", out + err).group(1))
    assert steps < 300, "stopped before the trial's steps"


def smoke_sweep(tmp_path_factory) -> SmokeSweep:
    if "smoke" in _CACHE:
        return _CACHE["smoke"]
    from peg.sweep_spec import load_spec

    sweep_dir = tmp_path_factory.mktemp("sweep") / "smoke"
    spec = load_spec(SMOKE)
    trial = spec.trials()[0]
    logdir = sweep_dir / "trials" / trial.name
    _stop_mid_run(trial.train_args(logdir), logdir)
    stopped_metrics = (logdir / "metrics.jsonl").read_bytes()
    first = peg("sweep", SMOKE, "--dir", sweep_dir, "--num-cpus", "2")
    metrics = {
        p.parent.name: p.read_bytes() for p in (sweep_dir / "trials").glob("*/metrics.jsonl")
    }
    state = json.loads((sweep_dir / "sweep.json").read_text())["trials"]
    start = time.time()
    rerun = peg("sweep", SMOKE, "--dir", sweep_dir, "--num-cpus", "2")
    _CACHE["smoke"] = SmokeSweep(
        sweep_dir, trial.name, stopped_metrics, first, rerun, time.time() - start, metrics, state
    )
    return _CACHE["smoke"]

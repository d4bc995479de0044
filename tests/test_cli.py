"""End-to-end runs of the `peg` command in a subprocess, and its handling of bad input."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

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


def tree_digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    logdir = tmp_path_factory.mktemp("runs") / "debug"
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
    )
    assert first.returncode == 0, first.stderr
    return logdir, first


@pytest.mark.slow
def test_train_evaluates_checkpoints_and_resumes(trained_run):
    logdir, first = trained_run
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
    logdir, _ = trained_run
    out = peg("eval", "--logdir", str(logdir))
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert set(result) >= {"success_mean", "success_per_goal", "env_steps"}
    assert len(result["success_per_goal"]) == 11


def test_envs_lists_every_environment():
    out = peg("envs")
    assert out.returncode == 0
    for name in ("pointmaze", "pointmaze-pixel"):
        assert name in out.stdout
    assert "Box(-0.95, 0.95, (2,), float32)" in out.stdout


def _bad_inputs(tmp: Path) -> list[tuple[list[str], str]]:
    a_file = tmp / "a-file"
    a_file.write_text("x")
    # Root may write anywhere permission bits forbid, but not into /proc.
    locked = Path("/proc") if os.geteuid() == 0 else tmp / "locked"
    if locked != Path("/proc"):
        locked.mkdir(exist_ok=True)
        locked.chmod(0o500)
    return [
        (["train", "--env", "nope"], "unknown env 'nope'; valid choices: pointmaze"),
        (["train", "--preset", "huge"], "unknown preset 'huge'; valid choices: paper, cpu, debug"),
        (["train", "--steps", "-5"], "steps must be a positive integer, got -5"),
        (["train", "--steps", "abc"], "--steps"),
        (["train", "--batch", "0"], "batch must be a positive integer"),
        (["train", "--method", "magic"], "unknown method 'magic'; valid choices: peg"),
        (["train", "--logdir", str(a_file)], "is not a directory"),
        (["train", "--logdir", str(a_file / "run")], "which is a file"),
        (["train", "--logdir", str(locked / "run")], "is not writable"),
        (["train", "--device", "tpu"], "--device"),
        (["train", "--planner.kind", "gradient"], "--planner.kind"),
        (["train", "--model.deter", "1.5"], "--model.deter"),
        (["train", "--behavior.discount", "1.5"], "behavior.discount must be in (0, 1]"),
        (["train", "--picker", "oracle"], "unknown picker 'oracle'; valid choices: peg"),
        (["train", "--schedule", "later"], "unknown schedule 'later'; valid choices: go-explore"),
        (["train", "--no-such-flag", "1"], "no-such-flag"),
        (["frobnicate"], "unknown command 'frobnicate'"),
        (["eval", "--logdir", str(tmp / "missing")], "is not a run directory"),
    ]


def test_bad_input_is_one_clear_line_and_touches_nothing(trained_run, tmp_path):
    logdir, _ = trained_run
    before = tree_digest(logdir)
    for args, expected in _bad_inputs(tmp_path):
        # Train commands point at the existing run so that any write to it would be caught.
        if args[0] == "train" and "--logdir" not in args:
            args = [*args, "--logdir", str(logdir)]
        out = peg(*args)
        assert out.returncode == 2, (args, out.stderr)
        lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1, (args, out.stderr)
        assert "Traceback" not in out.stderr
        assert expected in lines[0], (args, lines[0])
    # A changed config on resume is refused, naming the field.
    out = peg(
        "train",
        "--env",
        "pointmaze",
        "--preset",
        "debug",
        "--batch",
        "5",
        "--logdir",
        str(logdir),
        "--no-progress",
    )
    assert out.returncode == 2 and "batch was 4, now 5" in out.stderr
    assert tree_digest(logdir) == before

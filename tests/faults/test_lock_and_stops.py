"""One trainer per run directory (a second is refused, the first unharmed; a killed one leaves no
stale lock; `lock_holder` names the live one), stops that take effect between two updates yet
resume exactly, a one-line interrupt during start-up, and the progress line's ETA."""

from __future__ import annotations

import signal
import time

import numpy as np
from faultkit import (
    STEPS,
    TALLY,
    Run,
    check_finished_run,
    episode_arrays,
    episode_files,
    peg,
    stable,
    train_args,
)

from peg.run.logger import read_metrics
from peg.run.progress import Progress, rate_and_eta
from peg.run.rundir import LOCK_NAME, lock_holder


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("peg-fault:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _same_as_reference(logdir, reference_run) -> None:
    assert stable(read_metrics(logdir / "metrics.jsonl")) == stable(
        read_metrics(reference_run / "metrics.jsonl")
    )
    for a, b in zip(episode_files(logdir), episode_files(reference_run), strict=True):
        ea, eb = episode_arrays(a), episode_arrays(b)
        assert ea.keys() == eb.keys() and all(np.array_equal(ea[k], eb[k]) for k in ea)


def test_a_second_trainer_is_refused_and_the_first_keeps_its_files(reference_run, tmp_path):
    logdir = tmp_path / "run"
    first = Run(train_args(logdir), pause="collect:0")
    assert first.wait_point("collect", 3)  # two batches on disk, a third being collected
    first.signal(signal.SIGSTOP)  # holds the lock for as long as the second one needs
    second = peg(*train_args(logdir))
    assert second.returncode == 2
    line = _one_line(second.stderr)
    assert f"is in use by another peg train (pid {first.proc.pid})" in line
    assert lock_holder(logdir) == first.proc.pid  # asked of the OS: the refused one changed nothing
    # Readers keep working on the locked, running directory.
    report = peg("report", str(logdir), "--out", str(tmp_path / "report"))
    assert report.returncode == 0, report.stderr
    first.signal(signal.SIGCONT)
    code, _, err = first.finish()
    assert code == 0, err
    check_finished_run(logdir, STEPS)  # metrics logged once, no episode overwritten
    _same_as_reference(logdir, reference_run)
    TALLY["second trainers refused"] += 1


def test_a_killed_trainer_leaves_no_stale_lock(tmp_path):
    logdir = tmp_path / "run"
    run = Run(train_args(logdir, 200), pause="collect:30")
    assert run.wait_point("collect", 1)  # paused in its first collect, holding the lock
    assert lock_holder(logdir) == run.proc.pid
    run.proc.kill()
    run.finish()
    # The file still names the killed trainer, but nobody holds the lock.
    assert (logdir / LOCK_NAME).read_text().strip() == str(run.proc.pid)
    assert lock_holder(logdir) is None and lock_holder(tmp_path / "no-run") is None
    out = peg(*train_args(logdir, 200))
    assert out.returncode == 0, out.stderr
    TALLY["SIGKILLs survived"] += 1


def test_a_stop_inside_a_batch_comes_between_updates_and_resumes_exactly(reference_run, tmp_path):
    """Debug preset: 3 pretraining updates, then 4 updates inside each batch of episodes. A
    SIGINT before the first in-batch update stops right after it (before, the batch ran on to its
    end: 3 more updates); the batch is redone on resume, bit for bit as never stopped."""
    logdir = tmp_path / "run"
    run = Run(train_args(logdir), pause="update:0.3")
    assert run.wait_point("update", 4)
    sent = time.monotonic()
    run.signal(signal.SIGINT)
    code, out, err = run.finish()
    assert code == 0, err
    assert time.monotonic() - sent < 10
    assert run.points["update"] == 4, "no update after the one in flight"
    assert "stopped by SIGINT at 200 env steps; checkpoint saved" in out
    assert '"success_mean"' not in out, "a stop prints no earlier evaluation as its result"
    assert not list(logdir.rglob("*.tmp"))
    resumed = peg(*train_args(logdir))
    assert resumed.returncode == 0, resumed.stderr
    check_finished_run(logdir, STEPS)
    _same_as_reference(logdir, reference_run)
    assert not (logdir / "metrics.jsonl.cut").exists()
    TALLY["stops inside a batch resumed exactly"] += 1


def test_sigint_during_start_up_is_one_line_and_exit_130(tmp_path):
    logdir = tmp_path / "run"
    run = Run(train_args(logdir), pause="start:30")
    assert run.wait_point("start", 1)
    run.signal(signal.SIGINT)
    code, _, err = run.finish()
    assert code == 130
    assert _one_line(err) == "peg: interrupted; nothing was lost, rerun the same command"
    assert not logdir.exists(), "nothing is written before the trainer is set up"
    TALLY["start-up interrupts"] += 1


def test_progress_eta_comes_from_the_rate_since_the_start():
    assert rate_and_eta(0, 1000, (10.0, 0), 10.0) == ("-", "-:--:--")
    assert rate_and_eta(3600, 400_000, (0.0, 0), 900.0) == ("4", "27:31:40")
    # Resumed at 1000 steps: the rate counts only the steps of this process.
    assert rate_and_eta(1500, 2000, (100.0, 1000), 200.0) == ("5", "0:01:40")
    assert rate_and_eta(2000, 2000, (0.0, 0), 10.0) == ("200", "0:00:00")


def test_progress_eta_waits_for_training_and_ignores_the_prefills_rate():
    progress = Progress(1000, prefill=100, enabled=False)
    assert progress.rate_and_eta(0, 0.0) == ("-", "after prefill")
    assert progress.rate_and_eta(50, 0.05) == ("1000", "after prefill")  # random actions: fast
    assert progress.rate_and_eta(100, 0.1) == ("-", "-:--:--")  # training starts: a new rate
    assert progress.rate_and_eta(200, 10.1) == ("10", "0:01:20")
    resumed = Progress(1000, prefill=100, enabled=False)  # past the prefill: one phase
    assert resumed.rate_and_eta(500, 0.0) == ("-", "-:--:--")
    assert resumed.rate_and_eta(600, 10.0) == ("10", "0:00:40")

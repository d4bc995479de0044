"""A killed run resumes with every counter continuous and nothing lost; a signalled run resumes
exactly as if it had never stopped."""

from __future__ import annotations

import random
import signal
import time

import numpy as np
import torch
from faultkit import (
    STEPS,
    TALLY,
    Run,
    check_finished_run,
    check_run_dir,
    episode_arrays,
    episode_files,
    lost_data,
    peg,
    stable,
    train_args,
)

from peg.run.logger import read_metrics
from peg.run.trainer import Trainer

KILL_STEPS = 800
# (fault point, most occurrences to wait for, pause at the point in seconds). "anytime" kills
# at a random moment after a batch of episodes started, without any pause.
# The order and the counts keep every kill well before the end of the run.
KILLS = [
    ("episode-write", 3, 0.5),
    ("update", 6, 0.3),
    ("anytime", 1, 0.0),
    ("checkpoint-write", 2, 0.5),
    ("collect", 2, 0.3),
    ("anytime", 1, 0.0),
    ("checkpoint-write", 1, 0.5),
    ("update", 3, 0.3),
]
TEMP_OF = {"episode-write": "replay/*.npz.tmp", "checkpoint-write": "checkpoints/*.pt.tmp"}


def test_sigkill_at_random_moments_loses_nothing(tmp_path):
    logdir = tmp_path / "run"
    args = train_args(logdir, KILL_STEPS)
    rng = random.Random(20240917)
    seen = {"episodes": {}, "metrics_lines": []}
    lost, newer_kills = [], 0
    for phase, most, pause in KILLS:
        point = "collect" if phase == "anytime" else phase
        run = Run(args, pause=f"{point}:{pause}")
        count = rng.randint(1, most)
        assert run.wait_point(point, count), f"run ended before {point} x{count}"
        delay = rng.uniform(0.2, 1.5) if phase == "anytime" else rng.uniform(0.0, pause * 0.6)
        time.sleep(delay)
        assert run.proc.poll() is None, f"run ended before the kill at {phase}"
        run.signal(signal.SIGKILL)
        rc, _, err = run.finish()
        assert rc == -signal.SIGKILL, err
        if phase in TEMP_OF:
            # The kill landed inside the write window: the temp file is there, not yet renamed.
            assert list(logdir.glob(TEMP_OF[phase])), f"no temp file after a kill at {phase}"
        now = check_run_dir(logdir)
        lost += lost_data(seen, logdir)
        TALLY["episode files re-checked intact after a kill"] += len(seen["episodes"])
        TALLY["metrics lines re-checked kept after a kill"] += len(seen["metrics_lines"])
        seen = {
            "episodes": {**seen["episodes"], **now["episodes"]},
            "metrics_lines": seen["metrics_lines"] + now["metrics_lines"],
        }
        TALLY["sigkill"] += 1
        TALLY[f"sigkill during {phase}"] += 1
        ckpts = sorted((logdir / "checkpoints").glob("ckpt-*.pt"))
        episodes = len(episode_files(logdir))
        saved = torch.load(ckpts[-1], weights_only=False)["counters"]["episodes"] if ckpts else 0
        newer_kills += episodes > saved
    out = peg(*args)
    lost += lost_data(seen, logdir)
    TALLY["data lost"] += len(lost)
    assert not lost, "\n".join(lost)
    assert out.returncode == 0, out.stderr
    check_finished_run(logdir, KILL_STEPS)
    # The resumes that must keep, and continue after, episodes the checkpoint does not know.
    assert newer_kills > 0, "no kill left episodes newer than the checkpoint"
    TALLY["sigkill with episodes newer than the checkpoint"] += newer_kills
    TALLY["episode files re-checked intact after a kill"] += len(seen["episodes"])
    TALLY["metrics lines re-checked kept after a kill"] += len(seen["metrics_lines"])
    TALLY["episodes on disk after the kill test (all checked)"] += len(episode_files(logdir))


def test_a_kill_after_the_final_evaluation_before_its_checkpoint_is_not_finished(tmp_path):
    """SIGKILL while the checkpoint after the final evaluation is being written: `peg sweep` must
    not count the run finished on its metrics alone, and rerunning the command ends it with the
    final checkpoint."""
    from peg.sweep import is_finished

    steps = 300  # debug preset: a checkpoint at 200 env steps, the eval at 300, its checkpoint
    logdir = tmp_path / "run"
    args = train_args(logdir, steps)
    run = Run(args, pause="checkpoint-write:1")
    writes = 0
    while True:
        writes += 1
        assert run.wait_point("checkpoint-write", writes), "run ended before its final checkpoint"
        evals = [e for e in read_metrics(logdir / "metrics.jsonl") if "eval/success_mean" in e]
        if evals and evals[-1]["step"] >= steps:
            break
    run.signal(signal.SIGKILL)
    rc, _, err = run.finish()
    assert rc == -signal.SIGKILL, err
    assert not is_finished(logdir, steps), "finished by its metrics, with an older checkpoint"
    out = peg(*args)
    assert out.returncode == 0, out.stderr
    assert is_finished(logdir, steps)
    check_finished_run(logdir, steps)
    TALLY["sigkill between the final evaluation and its checkpoint"] += 1


def test_sigterm_and_sigint_save_and_resume_exactly(reference_run, tmp_path):
    """Stopped twice by signals at seeded moments, the run ends with the same metrics (but wall
    clock) and the same episodes, bit for bit, as the uninterrupted reference run."""
    logdir = tmp_path / "run"
    args = train_args(logdir)
    rng = random.Random(77)
    for signum, point in ((signal.SIGTERM, "update"), (signal.SIGINT, "collect")):
        run = Run(args, pause=f"{point}:0.3")
        count = rng.randint(2, 6) if point == "update" else rng.randint(1, 2)
        assert run.wait_point(point, count)
        run.signal(signum)
        rc, out, err = run.finish()
        name = signal.Signals(signum).name
        assert rc == 0, err
        assert f"stopped by {name}" in out and "Resume with the same command" in out, out
        assert sorted((logdir / "checkpoints").glob("ckpt-*.pt")), "no checkpoint after a signal"
        assert not list(logdir.rglob("*.tmp"))
        TALLY[f"{name} stop and resume"] += 1
    out = peg(*args)
    assert out.returncode == 0, out.stderr
    check_finished_run(logdir, STEPS)
    ours = read_metrics(logdir / "metrics.jsonl")
    ref = read_metrics(reference_run / "metrics.jsonl")
    assert stable(ours) == stable(ref)
    assert not (logdir / "metrics.jsonl.cut").exists(), "a signal stop cuts no metrics"
    for a, b in zip(episode_files(logdir), episode_files(reference_run), strict=True):
        ea, eb = episode_arrays(a), episode_arrays(b)
        assert ea.keys() == eb.keys() and all(np.array_equal(ea[k], eb[k]) for k in ea)
    TALLY["signal-resumed metrics events equal to the uninterrupted run"] += len(ours)


def test_resume_shows_the_picker_the_episodes_after_the_checkpoint(debug_cfg, tmp_path):
    cfg = debug_cfg
    cfg.logdir, cfg.steps = str(tmp_path / "run"), 300
    cfg.method, cfg.novelty.add_reached = "novelty", True
    Trainer(cfg).train()
    crashed = Trainer(cfg)
    rng_at_checkpoint = crashed.rng.bit_generator.state
    reached_at_checkpoint = len(crashed.picker.reached)  # final states not yet in the buffer
    new = crashed.collect(random_actions=False)  # two episodes, then "killed" before a checkpoint
    crashed.logger.close()
    resumed = Trainer(cfg)
    assert resumed.episodes == 8
    assert len(resumed.picker.reached) == reached_at_checkpoint + 2
    for got, ep in zip(resumed.picker.reached[-2:], new, strict=True):
        np.testing.assert_array_equal(got, np.float32(ep["state"][-1]))
    # The RNG is not the checkpoint's: the next episodes are not replays of the two kept ones.
    assert resumed.rng.bit_generator.state != rng_at_checkpoint
    resumed.logger.close()


def test_a_batch_cut_by_a_kill_between_its_writes_is_completed_not_repeated(debug_cfg, tmp_path):
    """A SIGKILL between the episode writes of one batch leaves part of it on disk: the resumed
    run collects only the episodes that batch lacks, so it ends at the steps, episodes and final
    evaluation of an uninterrupted run (before, it went on in whole batches, 50 steps past)."""
    cfg = debug_cfg  # 2 envs
    cfg.logdir, cfg.steps = str(tmp_path / "run"), 300
    Trainer(cfg).train()
    crashed = Trainer(cfg)
    crashed.collect(random_actions=False)  # episodes 6 and 7 written...
    crashed.logger.close()
    second = episode_files(cfg.logdir)[-1]
    assert second.name.startswith("ep-00000007-")
    second.unlink()  # ...the kill came between the two writes: only episode 6 is on disk
    cfg.steps = 400
    resumed = Trainer(cfg)
    assert resumed.episodes == 7
    resumed.train()
    check_finished_run(cfg.logdir, 400)

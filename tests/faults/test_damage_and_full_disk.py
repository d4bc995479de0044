"""Damage that used to be misread, and writes that fail: each is named in one line, what is
intact stays intact, and the run goes on (or resumes once space is back)."""

from __future__ import annotations

import errno
import json
import logging
import os
import resource
import signal
import subprocess

import numpy as np
import pytest
import torch
import yaml
from faultkit import PEG, TALLY, content_hash, env, peg, train_args, tree_digest
from matplotlib.figure import Figure
from torch.utils.tensorboard import SummaryWriter

from peg import sweep
from peg.cli import main
from peg.errors import WriteError
from peg.run.checkpoint import Checkpointer
from peg.run.logger import read_metrics
from peg.run.rundir import FOOTER, HEADER
from peg.run.trainer import Trainer

RESUME_STEPS = 700
GARBAGE = b"\x00\x9f\xff binary garbage \xfe\n"


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _episode(logdir, index: int):
    return sorted((logdir / "replay").glob(f"ep-{index:08d}-*.npz"))[0]


def _rewrite_episode(path, **changes) -> None:
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    for key, value in changes.items():
        if value is None:
            del arrays[key]
        else:
            arrays[key] = value
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def test_damage_is_named_set_aside_and_the_run_goes_on(copy_of_reference):
    """config.yaml cut short mid-file (still valid YAML), an episode of the wrong shape, one
    without a key, one with NaN states, a binary garbage line in metrics.jsonl: readers work
    on the damaged directory, and the resume names each damage and sets it aside."""
    logdir = copy_of_reference
    config = logdir / "config.yaml"
    text = config.read_bytes()
    cut = text[: text.index(b"critic_lr: ") + len(b"critic_lr: 8")]
    config.write_bytes(cut)
    assert isinstance(yaml.safe_load(cut), dict), "the cut file is valid YAML"
    shape = _episode(logdir, 3)
    _rewrite_episode(shape, state=np.zeros((51, 3), np.float32))
    missing = _episode(logdir, 4)
    _rewrite_episode(missing, success=None)
    nan = _episode(logdir, 6)
    with np.load(nan) as f:
        states = f["state"].copy()
    states[7] = np.nan
    _rewrite_episode(nan, state=states)
    damaged = {p: p.read_bytes() for p in (shape, missing, nan)}
    events = read_metrics(logdir / "metrics.jsonl")
    lines = (logdir / "metrics.jsonl").read_bytes().splitlines(keepends=True)
    (logdir / "metrics.jsonl").write_bytes(b"".join([*lines[:2], GARBAGE, *lines[2:]]))

    assert read_metrics(logdir / "metrics.jsonl") == events, "readers skip the garbage line"
    evaluated = peg("eval", "--logdir", str(logdir), "--episodes", "1")
    assert evaluated.returncode == 0, evaluated.stderr
    assert f"{config} was cut short" in evaluated.stderr
    assert "using the checkpoint's copy" in evaluated.stderr
    report = peg("report", str(logdir), "--out", str(logdir.parent / "report"))
    assert report.returncode == 0, report.stderr
    out = peg(*train_args(logdir, RESUME_STEPS))
    assert out.returncode == 0, out.stderr
    assert f"{config} was cut short" in out.stderr and "kept as config.yaml.corrupt" in out.stderr
    assert (logdir / "config.yaml.corrupt").read_bytes() == cut
    new = config.read_text()
    assert new.startswith(HEADER) and new.endswith(FOOTER)
    for path, data in damaged.items():
        assert f"skipping corrupt episode file {path}" in out.stderr
        assert path.with_name(path.name + ".corrupt").read_bytes() == data
        assert not path.exists()
    assert "'state' holds NaN or infinite values" in out.stderr
    assert (logdir / "metrics.jsonl.partial").read_bytes() == GARBAGE
    assert json.loads(out.stdout.strip().splitlines()[-1])["env_steps"] == RESUME_STEPS
    TALLY["damaged files resumed past"] += 5


def _legacy(logdir) -> None:
    """config.yaml as peg wrote it before HEADER/FOOTER, and checkpoints without the config's
    copy: a run directory of runs/study as it is today."""
    config = logdir / "config.yaml"
    data = yaml.safe_load(config.read_text())
    config.write_text(yaml.safe_dump(data, sort_keys=False))
    for path in (logdir / "checkpoints").glob("ckpt-*.pt"):
        state = torch.load(path, weights_only=False)
        del state["config"]
        torch.save(state, path)


def test_a_legacy_config_yaml_resumes_and_is_rewritten(copy_of_reference):
    logdir = copy_of_reference
    _legacy(logdir)
    episodes = {p.name: content_hash(p) for p in (logdir / "replay").glob("ep-*.npz")}
    out = peg(*train_args(logdir, RESUME_STEPS))
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr and "corrupt" not in out.stderr
    text = (logdir / "config.yaml").read_text()
    assert text.startswith(HEADER) and text.endswith(FOOTER)
    assert all(content_hash(logdir / "replay" / n) == h for n, h in episodes.items())
    state = Checkpointer(logdir / "checkpoints").load_latest()
    assert state["config"]["steps"] == RESUME_STEPS
    TALLY["legacy run directories resumed"] += 1


def test_a_legacy_config_that_disagrees_with_its_checkpoint_is_damage(copy_of_reference, caplog):
    """A legacy config.yaml cut short mid-file has no closing line to miss; its checkpoint's copy
    names it as damage, where today it read as a changed config."""
    logdir = copy_of_reference
    config = logdir / "config.yaml"
    data = yaml.safe_load(config.read_text())
    data["behavior"]["critic_lr"] = 8.0  # what a cut after "critic_lr: 8" reads as
    config.write_text(yaml.safe_dump(data, sort_keys=False))
    with caplog.at_level(logging.WARNING):
        assert main(train_args(logdir, RESUME_STEPS)) == 0
    assert "disagrees with its checkpoint (behavior.critic_lr is 8.0, was 8e-05)" in caplog.text
    assert (logdir / "config.yaml.corrupt").exists()
    TALLY["damaged files resumed past"] += 1


def test_only_a_remaining_checkpoint_is_offered(tmp_path, caplog):
    ck = Checkpointer(tmp_path)
    for n in (1, 2):
        ck.save({"n": n}, n)
        (tmp_path / f"ckpt-{n:010d}.pt").write_bytes(b"garbage")
    with caplog.at_level(logging.WARNING):
        assert ck.load_latest() is None
    first, last = (r.getMessage() for r in caplog.records)
    assert first.endswith("trying the previous one")
    assert last.endswith("no other checkpoint is left")


def test_a_stop_after_the_last_episode_reports_no_old_result(debug_cfg, tmp_path):
    debug_cfg.logdir, debug_cfg.steps, debug_cfg.eval_every = str(tmp_path / "run"), 300, 2
    trainer = Trainer(debug_cfg)
    collect = trainer.collect

    def then_stop(random_actions: bool):
        episodes = collect(random_actions)
        if trainer.env_steps >= debug_cfg.steps:
            trainer._stop_signal = signal.SIGTERM
        return episodes

    trainer.collect = then_stop
    assert trainer.train() == {}
    assert trainer.last_eval["env_steps"] < 300, "the evaluation it holds is an earlier one"


def _enospc(*_args, **_kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")


def test_a_file_size_limit_stops_the_run_in_one_line_and_it_resumes(tmp_path, reference_run):
    """A real failed write: RLIMIT_FSIZE makes the first write past 64 KiB fail (EFBIG, as a
    full disk fails with ENOSPC); that is the first checkpoint, larger than every other file."""
    logdir = tmp_path / "run"
    limit = 64 * 1024
    assert min(p.stat().st_size for p in (reference_run / "checkpoints").glob("*.pt")) > limit

    def small_disk() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    out = subprocess.run(
        [*PEG, *train_args(logdir, 300)],
        capture_output=True,
        text=True,
        env=env(),
        preexec_fn=small_disk,
        timeout=300,
    )
    assert out.returncode == 2, out.stderr
    line = _one_line(out.stderr)
    assert line.startswith("peg: error: could not write checkpoint") and "File too large" in line
    assert not list(logdir.rglob("*.tmp"))
    resumed = peg(*train_args(logdir, 300))
    assert resumed.returncode == 0, resumed.stderr
    TALLY["disk-full faults injected"] += 1


def test_every_other_write_path_fails_in_one_line(copy_of_reference, tmp_path, capsys, monkeypatch):
    """TensorBoard, figures, the report and sweep.json, each on a full disk."""
    logdir = copy_of_reference
    checkpoints = tree_digest(logdir / "checkpoints")
    with monkeypatch.context() as m:
        m.setattr(SummaryWriter, "add_scalar", _enospc)
        assert main(train_args(logdir, RESUME_STEPS)) == 2
    line = _one_line(capsys.readouterr().err)
    assert f"could not write TensorBoard events to {logdir / 'tensorboard'}" in line
    assert "No space left on device" in line and "metrics.jsonl holds every event" in line
    assert not list(logdir.rglob("*.tmp"))
    assert tree_digest(logdir / "checkpoints") == checkpoints
    report = tmp_path / "report"
    with monkeypatch.context() as m:
        m.setattr(Figure, "savefig", _enospc)
        for args, what in (
            (["figures", "--logdir", str(logdir)], f"the figures into {logdir / 'figures'}"),
            (["report", str(logdir), "--out", str(report)], f"the report into {report}"),
        ):
            assert main(args) == 2
            line = _one_line(capsys.readouterr().err)
            assert f"could not write {what}: No space left on device" in line, line
    with (
        monkeypatch.context() as m,
        pytest.raises(WriteError, match=r"could not write .*sweep\.json \(No space left"),
    ):
        m.setattr(os, "fsync", _enospc)  # the disk fills while the temp file is flushed
        sweep._write_json(tmp_path / "sweep.json", {"trials": []})
    assert not (tmp_path / "sweep.json.tmp").exists()
    TALLY["disk-full faults injected"] += 4

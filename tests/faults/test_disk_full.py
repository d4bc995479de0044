"""A write that fails (disk full) stops the run with one clear line and leaves every file that
was already written intact: no half-written checkpoint or episode, no temp file."""

from __future__ import annotations

import errno

import numpy as np
import torch
from faultkit import TALLY, train_args, tree_digest

from peg.cli import main
from peg.errors import WriteError
from peg.run.logger import Logger


def _enospc(*_args, **_kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_checkpoint_write_fails_keeps_previous(copy_of_reference, capsys, monkeypatch):
    logdir = copy_of_reference
    ckpts = logdir / "checkpoints"
    before = tree_digest(ckpts)
    real_save = torch.save

    def full_disk(obj, f, *args, **kwargs):
        real_save({"half": b"x" * 1000}, f)  # some bytes reach the temp file, then the disk fills
        _enospc()

    monkeypatch.setattr(torch, "save", full_disk)
    assert main(train_args(logdir, 700)) == 2
    line = _one_line(capsys.readouterr().err)
    assert "could not write checkpoint" in line and "No space left on device" in line
    newest = sorted(before)[-1]
    assert f"the previous checkpoint {newest} is intact" in line
    assert tree_digest(ckpts) == before, "earlier checkpoints untouched, no temp file"
    TALLY["disk-full faults injected"] += 1


def test_episode_write_fails_keeps_previous(copy_of_reference, capsys, monkeypatch):
    logdir = copy_of_reference
    before = tree_digest(logdir / "replay")
    ckpts = tree_digest(logdir / "checkpoints")
    real_write = np.lib.format.write_array
    calls = {"n": 0}

    def full_disk(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:  # the third array of the first new episode: a half-written zip
            _enospc()
        return real_write(*args, **kwargs)

    monkeypatch.setattr(np.lib.format, "write_array", full_disk)
    assert main(train_args(logdir, 700)) == 2
    line = _one_line(capsys.readouterr().err)
    assert "could not write episode 12" in line and "No space left on device" in line
    assert "the episodes already there are intact" in line
    assert tree_digest(logdir / "replay") == before, "no new, partial or temp episode file"
    assert tree_digest(logdir / "checkpoints") == ckpts
    TALLY["disk-full faults injected"] += 1


def test_metrics_write_fails_with_a_clear_error(tmp_path):
    logger = Logger(tmp_path, tensorboard=False)
    logger.log(1, {"a": 1.0})

    class FullDisk:
        def write(self, *_args):
            _enospc()

        flush = close = write

    logger._file.close()
    logger._file = FullDisk()
    try:
        logger.log(2, {"a": 2.0})
    except WriteError as e:
        assert "No space left on device" in str(e)
    else:
        raise AssertionError("no WriteError")
    logger.close()
    assert (tmp_path / "metrics.jsonl").read_text() == '{"step": 1, "a": 1.0}\n'
    TALLY["disk-full faults injected"] += 1

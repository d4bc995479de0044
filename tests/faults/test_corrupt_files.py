"""Damaged files in a run directory: each is kept aside (never overwritten), named in one clear
message, and the run goes on from what is intact."""

from __future__ import annotations

import json
import shutil

import pytest
import torch
from faultkit import TALLY, content_hash, episode_index, peg, train_args, tree_digest

from peg.cli import main
from peg.replay import Replay
from peg.run.checkpoint import Checkpointer
from peg.run.logger import read_metrics

RESUME_STEPS = 700
HALF_LINE = b'{"step": 650, "train/wm/lo'


@pytest.fixture(scope="module")
def damaged_run(reference_run, tmp_path_factory):
    """A copy of the reference run with its newest checkpoint truncated, one episode file
    truncated and a half-written last metrics line, resumed once to RESUME_STEPS."""
    logdir = tmp_path_factory.mktemp("damaged") / "run"
    shutil.copytree(reference_run, logdir)
    ckpts = sorted((logdir / "checkpoints").glob("ckpt-*.pt"))
    newest, previous = ckpts[-1], ckpts[-2]
    newest.write_bytes(newest.read_bytes()[: newest.stat().st_size // 2])
    episode = sorted((logdir / "replay").glob("ep-00000005-*.npz"))[0]
    episode.write_bytes(episode.read_bytes()[:300])
    with open(logdir / "metrics.jsonl", "ab") as f:
        f.write(HALF_LINE)
    damaged = {
        "newest": (newest.name, newest.read_bytes()),
        "previous": (previous.name, previous.read_bytes()),
        "episode": (episode.name, episode.read_bytes()),
    }
    out = peg(*train_args(logdir, RESUME_STEPS))
    TALLY["damaged files resumed past"] += 3
    return logdir, damaged, out


def test_truncated_checkpoint_falls_back_to_the_previous_one(damaged_run, reference_run):
    logdir, damaged, out = damaged_run
    assert out.returncode == 0, out.stderr
    name, data = damaged["newest"]
    kept = logdir / "checkpoints" / f"{name}.corrupt"
    assert kept.read_bytes() == data, "the damaged checkpoint is kept as it was"
    assert f"checkpoint {logdir / 'checkpoints' / name} is unreadable" in out.stderr
    assert f"kept as {name}.corrupt" in out.stderr
    previous_path = reference_run / "checkpoints" / damaged["previous"][0]
    previous = torch.load(previous_path, weights_only=False)
    resumed_from = previous["counters"]["env_steps"]
    # Events logged after that checkpoint were set aside, not lost; the history continues.
    cut = read_metrics(logdir / "metrics.jsonl.cut")
    ref = read_metrics(reference_run / "metrics.jsonl")
    assert cut == [e for e in ref if e["step"] > resumed_from] and cut
    events = read_metrics(logdir / "metrics.jsonl")
    train = [e["step"] for e in events if "train/updates" in e]
    assert train == sorted(set(train)) and train[-1] == RESUME_STEPS
    newest = Checkpointer(logdir / "checkpoints").load_latest()
    assert newest["counters"]["env_steps"] == RESUME_STEPS


def test_truncated_episode_file_is_skipped_and_kept(damaged_run):
    logdir, damaged, out = damaged_run
    assert out.returncode == 0, out.stderr
    name, data = damaged["episode"]
    kept = logdir / "replay" / f"{name}.corrupt"
    assert kept.read_bytes() == data
    assert f"skipping corrupt episode file {logdir / 'replay' / name}" in out.stderr
    files = sorted((logdir / "replay").glob("ep-*.npz"))
    indices = sorted([episode_index(p) for p in [*files, kept]])
    assert indices == list(range(RESUME_STEPS // 50)), "no index reused or skipped"
    replay = Replay(10**9, logdir / "replay")
    assert replay.load() == len(files) == RESUME_STEPS // 50 - 1
    assert len({content_hash(p) for p in files}) == len(files)
    assert json.loads(out.stdout.strip().splitlines()[-1])["env_steps"] == RESUME_STEPS


def test_half_written_metrics_line_is_kept_aside(damaged_run):
    logdir, _, out = damaged_run
    assert out.returncode == 0, out.stderr
    assert (logdir / "metrics.jsonl.partial").read_bytes() == HALF_LINE + b"\n"
    text = (logdir / "metrics.jsonl").read_text()
    assert text.endswith("\n")
    for line in text.splitlines():
        json.loads(line)


def test_checkpointer_keeps_every_damaged_checkpoint(tmp_path):
    ck = Checkpointer(tmp_path)
    for n in (1, 2):
        ck.save({"n": n}, n)
    for p in ck.paths():
        p.write_bytes(b"garbage")
    assert ck.load_latest() is None
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "ckpt-0000000001.pt.corrupt",
        "ckpt-0000000002.pt.corrupt",
    ]
    ck.save({"n": 2}, 2)
    (tmp_path / "ckpt-0000000002.pt").write_bytes(b"garbage again")
    assert ck.load_latest() is None
    assert (tmp_path / "ckpt-0000000002.pt.corrupt").read_bytes() == b"garbage"
    assert (tmp_path / "ckpt-0000000002.pt.corrupt.1").read_bytes() == b"garbage again"
    TALLY["damaged checkpoints kept"] += 3


def test_stale_checkpoint_temp_is_removed_by_the_next_save(tmp_path):
    ck = Checkpointer(tmp_path)
    (tmp_path / "ckpt-0000000007.pt.tmp").write_bytes(b"half a checkpoint")
    ck.save({"n": 8}, 8)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt-0000000008.pt"]


def _nonsense_configs(real: str) -> dict[str, bytes]:
    def edit(old: str, new: str) -> bytes:
        assert old in real
        return real.replace(old, new, 1).encode()

    return {
        "binary": b"\x00\xff\xfe\x80 not text",
        "empty": b"",
        "broken yaml": b"steps: [1, 2\nbatch: {",
        "a list": b"- steps\n- 600\n",
        "wrong type": edit("\nbatch: 4\n", "\nbatch: many\n"),
        "section not a mapping": edit("\nmodel:\n", "\nmodel: 7\nmodel_was:\n"),
        "unknown field": edit("\nsteps: 600\n", "\nsteps: 600\nfrobnicate: 1\n"),
        "impossible value": edit("\nseq_len: 10\n", "\nseq_len: 500\n"),
        "bad literal": edit("\ndevice: auto\n", "\ndevice: abacus\n"),
    }


def test_config_yaml_edited_into_nonsense_is_one_line_and_untouched(copy_of_reference, capsys):
    logdir = copy_of_reference
    path = logdir / "config.yaml"
    variants = _nonsense_configs(path.read_text())
    for what, data in variants.items():
        path.write_bytes(data)
        before = tree_digest(logdir)
        for args in (train_args(logdir), ["eval", "--logdir", str(logdir)]):
            code = main(args)
            err = capsys.readouterr().err
            lines = [ln for ln in err.splitlines() if ln.strip()]
            assert code == 2, (what, err)
            assert len(lines) == 1 and "is not a valid peg config" in lines[0], (what, err)
            assert tree_digest(logdir) == before, what
        TALLY["nonsense config.yaml variants"] += 1

"""Fault-injection helpers: `peg train` in a subprocess, kills at fault points, run-dir checks.

`TALLY` counts what the suite did (kills, signals, bad inputs, injected faults, ...); conftest
prints it at the end of the session, and with PEG_FAULT_REPORT=path writes it there as JSON.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np

from peg.replay import Replay
from peg.run.logger import read_metrics
from peg.run.rundir import LOCK_NAME

PEG = [sys.executable, "-m", "peg.cli"]
# The run the subprocess tests use: the debug preset, 600 env steps = 12 episodes of 50.
STEPS = 600
EPISODE_STEPS = 50


def train_args(logdir: Path, steps: int = STEPS, *extra: str) -> list[str]:
    return ["train", "--preset", "debug", "--steps", str(steps), "--no-progress",
            "--logdir", str(logdir), *extra]  # fmt: skip


VOLATILE = ("time/", "fps/")  # wall-clock metrics, the only ones allowed to differ

TALLY: Counter = Counter()


def env(**extra: str) -> dict[str, str]:
    out = {**os.environ, "PYTHONWARNINGS": "ignore"}
    out.pop("PEG_FAULT_PAUSE", None)  # fault points only where a test asks for them
    return {**out, **extra}


def peg(*args: str, timeout: float = 300, **extra_env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*PEG, *args], capture_output=True, text=True, timeout=timeout, env=env(**extra_env)
    )


def tree_digest(root: Path) -> dict[str, str]:
    """Hashes of every file under `root` but the lock file (it holds the last trainer's pid)."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(Path(root).rglob("*"))
        if p.is_file() and p.name != LOCK_NAME
    }


def stable(events: list[dict]) -> list[dict]:
    """Metrics events without the wall-clock keys."""
    return [{k: v for k, v in e.items() if not k.startswith(VOLATILE)} for e in events]


def episode_files(logdir: Path) -> list[Path]:
    return sorted((Path(logdir) / "replay").glob("ep-*.npz"))


def episode_index(path: Path) -> int:
    return int(path.name.split("-")[1])


def episode_arrays(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as f:
        return {k: f[k] for k in f.files}


def content_hash(path: Path) -> str:
    """Hash of an episode's arrays (not of the zip bytes)."""
    h = hashlib.sha256()
    for k, v in sorted(episode_arrays(path).items()):
        h.update(k.encode())
        h.update(np.ascontiguousarray(v).tobytes())
    return h.hexdigest()


class Run:
    """A `peg train` subprocess whose stderr is read line by line (fault-point announcements)."""

    def __init__(self, args: list[str], pause: str | None = None) -> None:
        extra = {"PEG_FAULT_PAUSE": pause} if pause else {}
        self.proc = subprocess.Popen(
            [*PEG, *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env(**extra),
        )
        self.points: Counter = Counter()
        self.stderr: list[str] = []
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            with self._cond:
                self.stderr.append(line)
                m = re.match(r"peg-fault: (\S+)", line)
                if m:
                    self.points[m[1]] += 1
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_point(self, name: str, count: int, timeout: float = 120) -> bool:
        """Wait until fault point `name` was reached `count` times; False if the run ended."""
        deadline = time.time() + timeout
        with self._cond:
            while self.points[name] < count:
                if self.proc.poll() is not None and not self._reader.is_alive():
                    return False
                left = deadline - time.time()
                if left <= 0:
                    raise TimeoutError(f"fault point {name} x{count} not reached")
                self._cond.wait(min(left, 0.2))
        return True

    def signal(self, signum: int) -> None:
        self.proc.send_signal(signum)

    def finish(self, timeout: float = 300) -> tuple[int, str, str]:
        # Not communicate(): it would read stderr too, racing the reader thread for its lines.
        self.proc.wait(timeout=timeout)  # stdout is a few lines: the pipe never fills
        assert self.proc.stdout is not None
        out = self.proc.stdout.read()
        self._reader.join(timeout=10)
        return self.proc.returncode, out, "".join(self.stderr)


def check_run_dir(logdir: Path) -> dict:
    """What must hold in a run directory at any moment, even right after a SIGKILL.

    Returns what it saw (each episode's content hash, inode and mtime; the complete metrics
    lines) for `lost_data`.
    """
    logdir = Path(logdir)
    files = episode_files(logdir)
    corrupt = sorted((logdir / "replay").glob("ep-*.npz.corrupt"))
    indices = sorted([episode_index(p) for p in files + corrupt])
    assert indices == list(range(len(indices))), f"episode indices have a gap or repeat: {indices}"
    # Every visible file loads. The inode and mtime tell a file rewritten with the same arrays.
    episodes = {p.name: (content_hash(p), p.stat().st_ino, p.stat().st_mtime_ns) for p in files}
    ckpts = sorted((logdir / "checkpoints").glob("ckpt-*.pt"))
    if ckpts:
        import torch

        state = torch.load(ckpts[-1], map_location="cpu", weights_only=False)
        assert state["counters"]["env_steps"] <= sum(
            int(p.name.split("-")[2].split(".")[0]) for p in files + corrupt
        )
    lines = []
    metrics = logdir / "metrics.jsonl"
    if metrics.exists():
        lines = [ln for ln in metrics.read_text().splitlines(keepends=True) if ln.endswith("\n")]
        for ln in lines:
            json.loads(ln)
    return {"episodes": episodes, "metrics_lines": lines}


def lost_data(before: dict, logdir: Path) -> list[str]:
    """What of `before` (from `check_run_dir`) is lost now, one line each: an episode file
    missing, holding other arrays, or written again (another inode or mtime, even with the
    same arrays); a complete metrics line neither in metrics.jsonl nor set aside in
    metrics.jsonl.cut."""
    logdir = Path(logdir)
    lost = []
    for name, (digest, inode, mtime) in before["episodes"].items():
        path = logdir / "replay" / name
        if not path.exists():
            lost.append(f"episode {name} is gone")
        elif content_hash(path) != digest:
            lost.append(f"episode {name} holds other arrays")
        elif (path.stat().st_ino, path.stat().st_mtime_ns) != (inode, mtime):
            lost.append(f"episode {name} was written again")
    kept = set((logdir / "metrics.jsonl").read_text().splitlines(keepends=True))
    cut = logdir / "metrics.jsonl.cut"
    if cut.exists():
        kept |= set(cut.read_text().splitlines(keepends=True))
    lost += [f"metrics line lost: {ln.strip()}" for ln in before["metrics_lines"] if ln not in kept]
    return lost


def check_finished_run(logdir: Path, steps: int) -> None:
    """A run directory after a run that reached `steps`: counters continuous, no duplicate
    episode, every episode in the replay once, metrics a single consistent history, final
    eval, a loadable checkpoint, no temp files."""
    import torch

    logdir = Path(logdir)
    files = episode_files(logdir)
    n = steps // EPISODE_STEPS
    assert [episode_index(p) for p in files] == list(range(n)), "episode indices 0..N-1"
    assert all(p.name.endswith(f"-{EPISODE_STEPS}.npz") for p in files)
    hashes = [content_hash(p) for p in files]
    assert len(set(hashes)) == len(hashes), "two episode files hold the same episode"
    replay = Replay(10**9, logdir / "replay")
    assert replay.load() == n and replay.total_steps == steps and replay.total_episodes == n
    events = read_metrics(logdir / "metrics.jsonl")
    train = [e for e in events if "train/updates" in e]
    evals = [e for e in events if "eval/success_mean" in e]
    for series in (train, evals):
        s = [e["step"] for e in series]
        assert s == sorted(set(s)), f"metrics steps repeat or go back: {s}"
    assert [e["train/updates"] for e in train] == sorted({e["train/updates"] for e in train})
    assert all(e["replay/episodes"] * EPISODE_STEPS == e["step"] for e in train)
    assert evals[-1]["step"] == steps, "final evaluation"
    ckpts = sorted((logdir / "checkpoints").glob("ckpt-*.pt"))
    state = torch.load(ckpts[-1], map_location="cpu", weights_only=False)
    assert state["counters"]["env_steps"] == steps and state["counters"]["episodes"] == n
    assert not list(logdir.rglob("*.tmp")), "temp files left behind"

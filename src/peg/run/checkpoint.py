"""Atomic checkpoints: write a temp file, fsync, rename; keep the previous good ones."""

from __future__ import annotations

import io
import logging
import os
import re
from pathlib import Path
from typing import Any

import torch

from peg import faults
from peg.errors import WriteError

log = logging.getLogger(__name__)
_NAME = re.compile(r"^ckpt-(\d{10})\.pt$")
_TMP = re.compile(r"^ckpt-(\d{10})\.pt\.tmp$")


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def keep_aside(path: Path, suffix: str) -> Path:
    """Rename `path` to `path + suffix` (then `.1`, `.2`, ... if taken); never overwrites."""
    target = path.with_name(path.name + suffix)
    n = 0
    while target.exists():
        n += 1
        target = path.with_name(f"{path.name}{suffix}.{n}")
    os.replace(path, target)
    return target


class Checkpointer:
    """Checkpoints `ckpt-<updates>.pt` in a directory; the newest `keep` are kept."""

    def __init__(self, directory: Path, keep: int = 2) -> None:
        self.directory = Path(directory)
        self.keep = keep

    def paths(self) -> list[Path]:
        if not self.directory.exists():
            return []
        found = [p for p in self.directory.iterdir() if _NAME.match(p.name)]
        return sorted(found, key=lambda p: int(_NAME.match(p.name).group(1)))

    def remove_stale_temps(self) -> None:
        """Temp files of a save that was killed before its rename (never a complete checkpoint)."""
        if not self.directory.exists():
            return
        for p in self.directory.iterdir():
            if _TMP.match(p.name):
                log.info("removing leftover temp checkpoint %s", p)
                p.unlink(missing_ok=True)

    def save(self, state: dict[str, Any], number: int) -> Path:
        """Write `ckpt-<number>.pt` atomically; on a write error (disk full, ...) the earlier
        checkpoints are untouched and `WriteError` is raised."""
        path = self.directory / f"ckpt-{number:010d}.pt"
        tmp = path.with_name(path.name + ".tmp")
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            self.remove_stale_temps()
            # Serialised in memory first: a write that fails is then an OSError naming its
            # cause, not the zip writer's "unexpected pos".
            buffer = io.BytesIO()
            torch.save(state, buffer)
            try:
                with open(tmp, "wb") as f:
                    f.write(buffer.getbuffer())
                    f.flush()
                    os.fsync(f.fileno())
                faults.point("checkpoint-write")
                os.replace(tmp, path)
            finally:
                tmp.unlink(missing_ok=True)
            _fsync_dir(self.directory)
        except OSError as e:
            previous = self.paths()
            kept = f"; the previous checkpoint {previous[-1].name} is intact" if previous else ""
            raise WriteError(
                f"could not write checkpoint {path} ({e.strerror or e}){kept}; "
                "free space and rerun the same command to resume"
            ) from e
        for old in self.paths()[: -self.keep]:
            old.unlink()
        return path

    def load_latest(self, map_location: Any = None, mmap: bool = False) -> dict[str, Any] | None:
        """The newest checkpoint that loads; damaged ones are renamed to `*.corrupt`, kept.
        `mmap`: tensors stay memory-mapped in the file (cheap when only the counters are read).

        Temp files are left alone here (a `peg eval` may run beside a training run that is
        writing one); the training run removes stale ones (`remove_stale_temps`)."""
        for path in reversed(self.paths()):
            try:
                return torch.load(path, map_location=map_location, weights_only=False, mmap=mmap)
            except Exception as e:
                bad = keep_aside(path, ".corrupt")
                log.warning(
                    "checkpoint %s is unreadable (%s); kept as %s, %s",
                    path,
                    str(e).splitlines()[0] if str(e) else type(e).__name__,
                    bad.name,
                    "trying the previous one" if self.paths() else "no other checkpoint is left",
                )
        return None


def checkpoint_env_steps(logdir: Path) -> int | None:
    """Env steps of a run directory's newest loadable checkpoint (None before the first)."""
    state = Checkpointer(Path(logdir) / "checkpoints").load_latest(map_location="cpu", mmap=True)
    return None if state is None else int(state["counters"]["env_steps"])

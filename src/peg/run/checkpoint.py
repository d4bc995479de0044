"""Atomic checkpoints: write a temp file, fsync, rename; keep the previous good ones."""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path
from typing import Any

import torch

log = logging.getLogger(__name__)
_NAME = re.compile(r"^ckpt-(\d{10})\.pt$")


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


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

    def save(self, state: dict[str, Any], number: int) -> Path:
        self.directory.mkdir(parents=True, exist_ok=True)
        path = self.directory / f"ckpt-{number:010d}.pt"
        tmp = path.with_name(path.name + ".tmp")
        try:
            with open(tmp, "wb") as f:
                torch.save(state, f)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        _fsync_dir(self.directory)
        for old in self.paths()[: -self.keep]:
            old.unlink()
        return path

    def load_latest(self, map_location: Any = None) -> dict[str, Any] | None:
        """The newest checkpoint that loads; damaged ones are renamed to `*.corrupt`, kept."""
        for path in reversed(self.paths()):
            try:
                return torch.load(path, map_location=map_location, weights_only=False)
            except Exception as e:
                bad = path.with_name(path.name + ".corrupt")
                log.warning("checkpoint %s is unreadable (%s); kept as %s", path, e, bad.name)
                os.replace(path, bad)
        return None

"""Metrics to metrics.jsonl (one JSON object per event) and TensorBoard."""

from __future__ import annotations

import contextlib
import json
import math
import os
from pathlib import Path
from typing import Any

from peg.errors import WriteError


def read_metrics(path: Path) -> list[dict[str, Any]]:
    """All complete events of a metrics.jsonl; a half-written last line is ignored."""
    events = []
    if not Path(path).exists():
        return events
    with open(path) as f:
        for line in f:
            if not line.endswith("\n"):
                break
            try:
                events.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return events


class Logger:
    """Writes namespaced scalar metrics (`train/...`, `eval/...`, `fps/...`) with the env step."""

    def __init__(
        self, logdir: Path, tensorboard: bool = True, keep_until: int | None = None
    ) -> None:
        """`keep_until`: on resume, the env step of the checkpoint the run continues from.
        Events after it describe updates that are redone; they move to `metrics.jsonl.cut`
        (and TensorBoard hides them), so metrics.jsonl is the history of the resumed run."""
        self.path = Path(logdir) / "metrics.jsonl"
        self._repair_tail()
        if keep_until is not None:
            self._cut_after(keep_until)
        self._file = open(self.path, "a")  # noqa: SIM115 - kept open for the run
        self._tb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            purge = None if keep_until is None else keep_until + 1
            self._tb = SummaryWriter(str(Path(logdir) / "tensorboard"), purge_step=purge)

    def _set_aside(self, name: str, data: bytes, cut: int) -> None:
        """Append `data[cut:]` to the side file `name`, then truncate metrics.jsonl at `cut`.

        Side files are only appended to: nothing cut is ever lost. A crash between the two
        steps leaves the lines in both files (never in neither)."""
        with open(self.path.with_name(name), "ab") as f:
            f.write(data[cut:])
            f.flush()
            os.fsync(f.fileno())
        with open(self.path, "r+b") as f:
            f.truncate(cut)
            os.fsync(f.fileno())

    def _repair_tail(self) -> None:
        """Drop a half-written last line (kept in metrics.jsonl.partial) before appending."""
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            cut = data.rfind(b"\n") + 1
            self._set_aside("metrics.jsonl.partial", data + b"\n", cut)

    def _cut_after(self, step: int) -> None:
        """Move the events from the first one logged after env step `step` to metrics.jsonl.cut."""
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        offset = 0
        for line in data.splitlines(keepends=True):
            try:
                logged = json.loads(line).get("step")
            except (json.JSONDecodeError, AttributeError):
                logged = None
            if isinstance(logged, int) and logged > step:
                self._set_aside("metrics.jsonl.cut", data, offset)
                return
            offset += len(line)

    def log(self, step: int, metrics: dict[str, Any]) -> None:
        event = {"step": int(step)}
        for k, v in metrics.items():
            event[k] = v if not isinstance(v, float) or math.isfinite(v) else str(v)
        try:
            self._file.write(json.dumps(event) + "\n")
            self._file.flush()
        except OSError as e:
            raise WriteError(
                f"could not write {self.path} ({e.strerror or e}); the events before are intact "
                "(a half-written last line is set aside on resume)"
            ) from e
        if self._tb is not None:
            for k, v in metrics.items():
                if isinstance(v, int | float) and not isinstance(v, bool):
                    self._tb.add_scalar(k, v, step)
            self._tb.flush()

    def close(self) -> None:
        # After a write error (already reported) closing flushes again and fails again.
        with contextlib.suppress(OSError):
            self._file.close()
        if self._tb is not None:
            self._tb.close()

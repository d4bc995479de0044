"""Metrics to metrics.jsonl (one JSON object per event) and TensorBoard."""

from __future__ import annotations

import contextlib
import json
import math
import os
from pathlib import Path
from typing import Any

from peg.errors import WriteError


def _event(line: bytes) -> dict[str, Any] | None:
    """The event of one complete metrics.jsonl line; None for a damaged line (binary garbage,
    not JSON, not an object)."""
    if not line.endswith(b"\n"):
        return None
    try:
        event = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None
    return event if isinstance(event, dict) else None


def read_metrics(path: Path) -> list[dict[str, Any]]:
    """All complete events of a metrics.jsonl; damaged lines and a half-written last line are
    skipped."""
    if not Path(path).exists():
        return []
    with open(path, "rb") as f:
        return [e for line in f if (e := _event(line)) is not None]


class Logger:
    """Writes namespaced scalar metrics (`train/...`, `eval/...`, `fps/...`) with the env step."""

    def __init__(
        self, logdir: Path, tensorboard: bool = True, keep_until: int | None = None
    ) -> None:
        """`keep_until`: on resume, the env step of the checkpoint the run continues from.
        Events after it describe updates that are redone; they move to `metrics.jsonl.cut`
        (and TensorBoard hides them), so metrics.jsonl is the history of the resumed run."""
        self.path = Path(logdir) / "metrics.jsonl"
        self._tb_dir = Path(logdir) / "tensorboard"
        self._repair()
        if keep_until is not None:
            self._cut_after(keep_until)
        self._file = open(self.path, "a")  # noqa: SIM115 - kept open for the run
        self._tb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            purge = None if keep_until is None else keep_until + 1
            try:
                self._tb = SummaryWriter(str(self._tb_dir), purge_step=purge)
            except OSError as e:
                raise self._tb_error(e) from e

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

    def _repair(self) -> None:
        """Move damaged lines (binary garbage, a half-written last line) to
        metrics.jsonl.partial before appending; only appended to, so nothing is lost."""
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        lines = data.splitlines(keepends=True)
        bad = [ln for ln in lines if _event(ln) is None]
        if not bad:
            return
        if data.endswith(b"\n") or len(bad) > 1:
            good = b"".join(ln for ln in lines if _event(ln) is not None)
            aside = b"".join(ln if ln.endswith(b"\n") else ln + b"\n" for ln in bad)
            self._rewrite("metrics.jsonl.partial", aside, good)
        else:  # only a half-written last line: truncate in place
            cut = data.rfind(b"\n") + 1
            self._set_aside("metrics.jsonl.partial", data + b"\n", cut)

    def _rewrite(self, name: str, aside: bytes, good: bytes) -> None:
        """Append `aside` to the side file `name`, then replace metrics.jsonl by `good`."""
        with open(self.path.with_name(name), "ab") as f:
            f.write(aside)
            f.flush()
            os.fsync(f.fileno())
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "wb") as f:
            f.write(good)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)

    def _cut_after(self, step: int) -> None:
        """Move the events from the first one logged after env step `step` to metrics.jsonl.cut."""
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        offset = 0
        for line in data.splitlines(keepends=True):
            logged = (_event(line) or {}).get("step")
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
            try:
                for k, v in metrics.items():
                    if isinstance(v, int | float) and not isinstance(v, bool):
                        self._tb.add_scalar(k, v, step)
                self._tb.flush()
            except OSError as e:
                raise self._tb_error(e) from e

    def _tb_error(self, e: OSError) -> WriteError:
        return WriteError(
            f"could not write TensorBoard events to {self._tb_dir} ({e.strerror or e}); "
            f"{self.path} holds every event logged; free space and rerun the same command to resume"
        )

    def close(self, quiet: bool = False) -> None:
        """Close the files; a write error is a WriteError unless `quiet` (after an error
        already being reported, closing flushes again and fails again)."""
        with contextlib.suppress(OSError):
            self._file.close()
        if self._tb is not None:
            try:
                self._tb.close()
            except OSError as e:
                if not quiet:
                    raise self._tb_error(e) from e

"""Metrics to metrics.jsonl (one JSON object per event) and TensorBoard."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any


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

    def __init__(self, logdir: Path, tensorboard: bool = True) -> None:
        self.path = Path(logdir) / "metrics.jsonl"
        self._repair_tail()
        self._file = open(self.path, "a")  # noqa: SIM115 - kept open for the run
        self._tb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(str(Path(logdir) / "tensorboard"))

    def _repair_tail(self) -> None:
        """Drop a half-written last line (kept in metrics.jsonl.partial) before appending."""
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            cut = data.rfind(b"\n") + 1
            self.path.with_name("metrics.jsonl.partial").write_bytes(data[cut:])
            with open(self.path, "r+b") as f:
                f.truncate(cut)

    def log(self, step: int, metrics: dict[str, Any]) -> None:
        event = {"step": int(step)}
        for k, v in metrics.items():
            event[k] = v if not isinstance(v, float) or math.isfinite(v) else str(v)
        self._file.write(json.dumps(event) + "\n")
        self._file.flush()
        if self._tb is not None:
            for k, v in metrics.items():
                if isinstance(v, int | float) and not isinstance(v, bool):
                    self._tb.add_scalar(k, v, step)
            self._tb.flush()

    def close(self) -> None:
        self._file.close()
        if self._tb is not None:
            self._tb.close()

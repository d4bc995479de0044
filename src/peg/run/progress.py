"""A terminal progress bar: env steps, fps and the latest evaluation success."""

from __future__ import annotations

import time
from typing import Any

from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn
from rich.progress import Progress as RichProgress


class Progress:
    def __init__(self, total: int, enabled: bool = True) -> None:
        self._bar = None
        if enabled:
            self._bar = RichProgress(
                TextColumn("[bold]train"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[fps]} steps/s"),
                TextColumn("eval {task.fields[success]}"),
                TimeRemainingColumn(),
            )
            self._bar.start()
            self._task = self._bar.add_task("train", total=total, fps="-", success="-")
        self._last: tuple[float, int] | None = None

    def update(self, steps: int, last_eval: dict[str, Any] | None) -> None:
        if self._bar is None:
            return
        now = time.time()
        fps = "-"
        if self._last is not None and now > self._last[0]:
            fps = f"{(steps - self._last[1]) / (now - self._last[0]):.0f}"
        self._last = (now, steps)
        success = "-" if not last_eval else f"{last_eval['success_mean']:.2f}"
        self._bar.update(self._task, completed=steps, fps=fps, success=success)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()

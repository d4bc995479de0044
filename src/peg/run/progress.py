"""A terminal progress bar: env steps, steps per second, the latest evaluation success, ETA."""

from __future__ import annotations

import time
from typing import Any

from rich.progress import BarColumn, MofNCompleteColumn, TextColumn
from rich.progress import Progress as RichProgress


def rate_and_eta(steps: int, total: int, first: tuple[float, int], now: float) -> tuple[str, str]:
    """(env steps per second, time left as H:MM:SS) from the steps taken since `first`
    (time, steps); dashes until a step was taken."""
    seconds, taken = now - first[0], steps - first[1]
    if seconds <= 0 or taken <= 0:
        return "-", "-:--:--"
    rate = taken / seconds
    left = max(total - steps, 0) / rate
    hours, rest = divmod(round(left), 3600)
    return f"{rate:.0f}", f"{hours}:{rest // 60:02d}:{rest % 60:02d}"


class Progress:
    """The bar of one `peg train` process (`enabled=False`: none)."""

    def __init__(self, total: int, prefill: int = 0, enabled: bool = True) -> None:
        self.total = total
        self.prefill = prefill
        self._bar = None
        if enabled:
            self._bar = RichProgress(
                TextColumn("[bold]train"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[fps]} steps/s"),
                TextColumn("eval {task.fields[success]}"),
                TextColumn("ETA {task.fields[eta]}"),
            )
            self._bar.start()
            self._task = self._bar.add_task(
                "train", total=total, fps="-", success="-", eta="-:--:--"
            )
        self._first: tuple[float, int] | None = None
        self._first_in_training = False

    def rate_and_eta(self, steps: int, now: float) -> tuple[str, str]:
        """`rate_and_eta` over the current phase: the random-action prefill is far faster than
        training, so its rate says nothing of the time left; the ETA waits for training."""
        training = steps >= self.prefill
        if self._first is None or (training and not self._first_in_training):
            self._first, self._first_in_training = (now, steps), training
        fps, eta = rate_and_eta(steps, self.total, self._first, now)
        return fps, eta if training else "after prefill"

    def update(self, steps: int, last_eval: dict[str, Any] | None) -> None:
        if self._bar is None:
            return
        fps, eta = self.rate_and_eta(steps, time.time())
        success = "-" if not last_eval else f"{last_eval['success_mean']:.2f}"
        self._bar.update(self._task, completed=steps, fps=fps, success=success, eta=eta)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()

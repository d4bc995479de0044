"""A logged metric of run directories at given env steps, read from their metrics.jsonl.

    python benchmarks/metric_at.py LABEL=RUN_DIR... --key train/wm/recon --at 10000 20000

Prints one JSON object per run: for each step in `--at`, the mean of `--key` over the events
logged in the window (step - window, step] (`--window`, default 2,000 env steps), so a noisy
training metric is compared between runs at the same point. Reads the run directories only.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def metric_at(run: Path, key: str, steps: list[int], window: int) -> dict[str, float | None]:
    """Mean of `key` over each window ending at a step of `steps` (None where nothing logged)."""
    logged = []
    with open(run / "metrics.jsonl") as f:
        for line in f:
            event = json.loads(line)
            if key in event:
                logged.append((event["step"], event[key]))
    at = np.asarray([s for s, _ in logged])
    values = np.asarray([v for _, v in logged])
    out: dict[str, float | None] = {}
    for step in steps:
        inside = (at > step - window) & (at <= step)
        out[str(step)] = round(float(values[inside].mean()), 5) if inside.any() else None
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("runs", nargs="+", help="LABEL=RUN_DIR")
    parser.add_argument("--key", required=True)
    parser.add_argument("--at", type=int, nargs="+", required=True)
    parser.add_argument("--window", type=int, default=2000)
    ns = parser.parse_args()
    for item in ns.runs:
        label, run = item.split("=", 1)
        values = metric_at(Path(run), ns.key, ns.at, ns.window)
        print(json.dumps({"run": label, "key": ns.key, "at": values}))


if __name__ == "__main__":
    main()

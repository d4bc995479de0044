"""Cost of loading one training batch: `Replay.sample` and `to_batch`, from run directories.

    OMP_NUM_THREADS=1 python benchmarks/batch_load.py RUN_DIR... [--batch 16] [--length 50]

Loads each run's replay into memory (as a resumed run does), then times 50 batches (median):
sampling the (batch, length) windows and turning them into tensors for the update. Prints one
JSON object per run. This is the work a prefetching thread could take off the update's path.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch
import yaml

from peg.replay import Replay
from peg.report.figures import iter_episodes
from peg.run.trainer import to_batch


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--length", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=50)
    ns = parser.parse_args()
    for run in ns.runs:
        capacity = yaml.safe_load((run / "config.yaml").read_text())["replay_capacity"]
        replay = Replay(capacity)
        for episode in iter_episodes(run / "replay"):
            replay.add(episode)
        if replay.num_steps == 0:
            raise SystemExit(f"{run}: no replay episodes under {run / 'replay'}")
        key = "image" if "image" in next(replay.episodes()) else "state"
        rng = np.random.default_rng(0)
        sample_ms, batch_ms = [], []
        for _ in range(ns.repeats):
            start = time.perf_counter()
            sample = replay.sample(ns.batch, ns.length, rng=rng)
            mid = time.perf_counter()
            to_batch(sample, key, torch.device("cpu"))
            sample_ms.append((mid - start) * 1e3)
            batch_ms.append((time.perf_counter() - mid) * 1e3)
        row = {
            "run": str(run),
            "observation": key,
            "replay_steps": replay.num_steps,
            "sample_ms": round(statistics.median(sample_ms), 3),
            "to_batch_ms": round(statistics.median(batch_ms), 3),
        }
        print(json.dumps(row))


if __name__ == "__main__":
    main()

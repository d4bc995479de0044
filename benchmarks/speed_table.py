"""Seconds per update for presets x precisions, as a Markdown table (docs/results/speed.md).

Run: .venv/bin/python benchmarks/speed_table.py [--presets paper cpu] [--repeats 3]
Each row is one `peg bench update` measurement (`peg.bench.bench_update`).
"""

from __future__ import annotations

import argparse
import json

from peg.bench import bench_update
from peg.config import base_config


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--env", default="pointmaze")
    parser.add_argument("--presets", nargs="+", default=["paper", "cpu"])
    parser.add_argument("--precisions", nargs="+", default=["fp32", "bf16"])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--jsonl", default=None, help="also append the raw results here")
    ns = parser.parse_args()
    print(
        "| preset | batch | precision | s / update | GFLOP / update | matmul rate (TFLOP/s) "
        "| FLOP floor (s) | achieved fraction |"
    )
    print("|---|---|---|---:|---:|---:|---:|---:|")
    for preset in ns.presets:
        for precision in ns.precisions:
            cfg = base_config(ns.env, (preset,))
            cfg.precision = precision
            r = bench_update(cfg, repeats=ns.repeats)
            rate = r[f"{r['precision']}_flops_per_s"]
            print(
                f"| {preset} | {r['batches_per_update']}x{r['batch'][0]}x{r['batch'][1]} "
                f"| {r['precision']} | {r['sec_per_update']:.2f} | {r['flops'] / 1e9:.1f} "
                f"| {rate / 1e12:.2f} | {r['flop_floor_s']:.3f} | {r['achieved_fraction']:.3f} |",
                flush=True,
            )
            if ns.jsonl:
                with open(ns.jsonl, "a") as f:
                    f.write(json.dumps(r) + "\n")


if __name__ == "__main__":
    main()

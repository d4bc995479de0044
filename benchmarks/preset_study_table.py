"""The preset study's table (docs/results/pointmaze.md) from what benchmarks/preset_study.sh kept.

    python benchmarks/preset_study_table.py DIR NAME [NAME ...] [--cpu-samples SAMPLES.jsonl]

DIR holds one folder per run (eval_5_episodes.json, rings.jsonl, explorer.jsonl, distance.jsonl,
config.yaml) and coverage.json; --cpu-samples is benchmarks/cpu_per_env_step.py's file for the
same runs. Prints a Markdown table, one column per run.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from cpu_per_env_step import summary


def jsonl_lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def reach(rings: list[dict], level: float = 0.5) -> int:
    """The largest maze distance (cells from the start cell) up to which every ring's same-cell
    success is at least `level`."""
    reached = -1
    for ring in sorted(rings, key=lambda r: r["cells_from_start"]):
        if ring["success_same_cell_mean"] < level:
            break
        reached = ring["cells_from_start"]
    return reached


def cells_success(rings: list[dict]) -> float:
    """The achiever's strict success over every cell of the maze (the rings' goals pooled)."""
    goals = sum(r["goals"] for r in rings)
    return sum(r["success_strict_mean"] * r["goals"] for r in rings) / goals


def reach_measures(path: Path) -> tuple[int, float]:
    """(farthest ring reached, success over every cell) of an `eval_distances.py --rings`
    file."""
    rings = jsonl_lines(path)
    return reach(rings), cells_success(rings)


def column(run_dir: Path, coverage: dict, cpu: float | None) -> dict[str, str]:
    """One run's cells of the table."""
    explorer = {r["actions"]: r for r in jsonl_lines(run_dir / "explorer.jsonl") if "actions" in r}
    policy, rand = explorer["policy sample"], explorer["uniform random"]
    d = jsonl_lines(run_dir / "distance.jsonl")[0]
    eval5 = json.loads((run_dir / "eval_5_episodes.json").read_text())
    at = coverage["coverage_at"]
    return {
        "env steps": f"{eval5['env_steps']:,}",
        "CPU s per env step": "-" if cpu is None else f"{cpu:.3f}",
        "hours of one core per 4e5 steps": "-" if cpu is None else f"{cpu * 4e5 / 3600:.1f}",
        "cells covered at 10k / 25k (of 100)": " / ".join(
            str(round(100 * at[k])) if k in at else "-" for k in ("10000", "25000")
        ),
        "reach: cells from start, same-cell success >= 0.5 at every distance": str(
            reach(jsonl_lines(run_dir / "rings.jsonl"))
        ),
        "explorer reward per step, policy / random actions": (
            f"{policy['intrinsic_reward_per_step']:.4f} / {rand['intrinsic_reward_per_step']:.4f}"
            f" ({policy['intrinsic_reward_per_step'] / rand['intrinsic_reward_per_step']:.2f}x)"
        ),
        "explorer displacement in 15 imagined steps, policy / random": (
            f"{policy['displacement']:.2f} / {rand['displacement']:.2f}"
        ),
        "D x 15 at gaps 0 / 15 / 49 / other sequence": " / ".join(
            f"{d[k]:.1f}" for k in ("gap_0", "gap_15", "gap_49", "other_sequence")
        ),
        "success, 5 episodes per goal (11 goals)": f"{eval5['success_mean']:.3f}",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dir", type=Path)
    parser.add_argument("names", nargs="+")
    parser.add_argument("--cpu-samples", type=Path, default=None)
    ns = parser.parse_args()
    coverage = {r["run"]: r for r in json.loads((ns.dir / "coverage.json").read_text())}
    cpu = {}
    if ns.cpu_samples is not None:
        for row in summary(ns.cpu_samples):
            name = Path(row["run"]).name
            if row["cpu_s_per_env_step"] is not None and row["steps"][1] - row["steps"][0] >= 500:
                cpu[name] = row["cpu_s_per_env_step"]
    cols = {n: column(ns.dir / n, coverage[n], cpu.get(n)) for n in ns.names}
    random = coverage.get("random actions", {}).get("coverage_at", {})
    print("| | " + " | ".join(f"`{n}`" for n in ns.names) + " | random actions |")
    print("|---|" + "---:|" * (len(ns.names) + 1))
    for key in next(iter(cols.values())):
        extra = "-"
        if key.startswith("cells covered"):
            extra = " / ".join(
                str(round(100 * random[k])) if k in random else "-" for k in ("10000", "25000")
            )
        print(f"| {key} | " + " | ".join(cols[n][key] for n in ns.names) + f" | {extra} |")


if __name__ == "__main__":
    main()

"""How far right a Mario run's training episodes got, from its replay files.

    python benchmarks/mario_progress.py RUN_DIR [--bins 4]

Prints one JSON object per block of episodes (in order): the env steps at its end, the median
and maximum final x position (in World 1-1 pixels), and which of the 11 goals' x positions some
episode of the block passed (the state rule's |x - goal_x| < 16 aside, any x >= goal_x - 16 in
the goal's world and stage). Reads the run directory only.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from peg.envs.registry import make_env
from peg.report.figures import iter_episodes


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("run", type=Path)
    parser.add_argument("--bins", type=int, default=4)
    ns = parser.parse_args()
    goals = make_env("mario").eval_goals()  # rows (x, y, world, stage)
    episodes = list(iter_episodes(ns.run / "replay"))
    steps = np.cumsum([len(ep["action"]) - 1 for ep in episodes])
    for block in np.array_split(np.arange(len(episodes)), ns.bins):
        states = [episodes[i]["state"] for i in block]
        final_x = np.array([s[-1, 0] for s in states])
        passed = [
            g
            for g, (gx, _, world, stage) in enumerate(goals)
            if any(
                ((s[:, 2] == world) & (s[:, 3] == stage) & (s[:, 0] >= gx - 16)).any()
                for s in states
            )
        ]
        row = {
            "episodes": f"{block[0]}-{block[-1]}",
            "env_steps_at_end": int(steps[block[-1]]),
            "final_x_median": float(np.median(final_x)),
            "max_x": float(max(s[:, 0].max() for s in states)),
            "goals_passed": passed,
        }
        print(json.dumps(row))


if __name__ == "__main__":
    main()

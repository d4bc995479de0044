"""Where a Point Maze run's goal picker put its training goals, against uniform goals.

    python benchmarks/goal_cells.py LABEL=RUN_DIR... [--last N] [--json OUT]

For each run (vector or pixel Point Maze), from the training episodes in its replay after the
random prefill (whose goals are evaluation goals; the last `--last`, all by default): how many
goals were chosen, the fraction of the maze's 100 cells holding at least one
of them, and their mean maze distance from the start cell (in cells, walls respected). The same
numbers for as many goals drawn uniformly in the goal bounds (mean of 20 draws, seed 0) are the
reference: a picker that spreads goals like uniform sampling covers about as many cells.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import yaml

from peg.envs.pointmaze import bfs_distances, cell_of, load_layout
from peg.report.figures import iter_episodes


def spread(goals: np.ndarray, distance: np.ndarray) -> tuple[float, float]:
    """(fraction of cells holding a goal, mean maze distance of the goals from the start)."""
    cells = cell_of(goals)
    held = np.zeros(distance.shape, bool)
    held[cells[:, 0], cells[:, 1]] = True
    return float(held.mean()), float(distance[cells[:, 0], cells[:, 1]].mean())


def picked_goals(run: Path) -> np.ndarray:
    """Goal positions (N, 2) of the run's episodes collected after the prefill, in order."""
    prefill = yaml.safe_load((run / "config.yaml").read_text())["prefill"]
    goals, steps = [], 0
    for ep in iter_episodes(run / "replay"):
        if steps >= prefill and "goal" in ep:
            goals.append(np.asarray(ep["goal"]).reshape(-1)[:2])
        steps += len(ep["action"])
    return np.asarray(goals).reshape(-1, 2)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("runs", nargs="+", help="LABEL=RUN_DIR")
    parser.add_argument("--last", type=int, default=0, help="only the last N episodes (0: all)")
    parser.add_argument("--json", type=Path, default=None)
    ns = parser.parse_args()
    maze = load_layout()
    distance = bfs_distances(maze, maze.start_cell)
    rng = np.random.default_rng(0)
    rows = []
    for item in ns.runs:
        label, _, run = item.partition("=")
        goals = picked_goals(Path(run))
        goals = goals[-ns.last :] if ns.last else goals
        if len(goals) == 0:
            raise SystemExit(f"{run}: no training episodes with a goal in its replay")
        uniform = [
            spread(rng.uniform(maze.low, maze.high, goals.shape), distance) for _ in range(20)
        ]
        cells, mean_distance = spread(goals, distance)
        rows.append(
            {
                "run": label,
                "goals": len(goals),
                "goal_cells": round(cells, 3),
                "mean_maze_distance": round(mean_distance, 2),
                "uniform_goal_cells": round(float(np.mean([u[0] for u in uniform])), 3),
                "uniform_mean_maze_distance": round(float(np.mean([u[1] for u in uniform])), 2),
            }
        )
        print(json.dumps(rows[-1]))
    if ns.json:
        ns.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()

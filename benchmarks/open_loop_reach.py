"""Does the world model think the achiever's real episodes reach their goals? Point Maze.

    python benchmarks/open_loop_reach.py CKPT_DIR

For every cell of the maze as a goal, one deterministic achiever episode in the real maze (as
`eval_distances.py --rings` runs them), then the world model's open-loop prediction of
the same episode from its first observation with its actions (`report.figures.open_loop`: the
prior's mean, no sampling). One JSON line per band of `eval_distances.BAND` cells of maze
distance from the start: the share of real episodes that enter the goal's cell, the share of
predicted paths that do, the share of real failures the model predicts as successes, and the
mean distance between the real and the predicted position at the episode's last step. A model
that is optimistic about long paths predicts successes the maze refuses. Reads the directory
only.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from eval_distances import BAND, band_label, enters_cell

from peg.envs.pointmaze import bfs_distances, load_layout
from peg.report.figures import open_loop
from peg.report.reproduction import git_commit
from peg.run.env_config import make_run_env
from peg.run.evaluate import goal_episodes, load_run


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("ckpt_dir", type=Path)
    ns = parser.parse_args()
    cfg, agent, state = load_run(ns.ckpt_dir)
    torch.manual_seed(0)  # the posterior is sampled while acting
    maze = load_layout(cfg.pointmaze.layout)
    dist = bfs_distances(maze, maze.start_cell)
    cells = np.argwhere(maze.reachable).astype(np.float32)
    envs = [make_run_env(cfg) for _ in range(len(cells))]
    episodes = goal_episodes(envs, agent, cells, np.random.default_rng(0))
    key = agent.wm.spec.kind
    rows: dict[int, list[tuple[bool, bool, float]]] = {}
    for cell, ep in zip(cells, episodes, strict=True):
        pred = open_loop(agent, ep, key, context=1)[:, :2].astype(np.float64)
        real = bool(enters_cell(maze, ep["state"][:, :2], cell))
        imagined = bool(enters_cell(maze, pred, cell))
        error = float(np.linalg.norm(pred[-1] - ep["state"][-1, :2]))
        rows.setdefault(int(dist[int(cell[0]), int(cell[1])]) // BAND, []).append(
            (real, imagined, error)
        )
    commit = git_commit(Path(__file__).parent, ("src", "benchmarks"))
    for band, results in sorted(rows.items()):
        real, imagined, error = (np.array(x) for x in zip(*results, strict=True))
        failed = ~real
        line = {
            "env_steps": int(state["counters"]["env_steps"]),
            "cells_from_start": band_label(band),
            "goals": len(results),
            "real_success": round(float(real.mean()), 3),
            "predicted_success": round(float(imagined.mean()), 3),
            "real_failures_predicted_as_successes": (
                round(float(imagined[failed].mean()), 3) if failed.any() else None
            ),
            "final_position_error": round(float(error.mean()), 3),
            "commit": commit,
        }
        print(json.dumps(line))


if __name__ == "__main__":
    main()

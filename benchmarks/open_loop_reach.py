"""Does the world model think the achiever's real episodes reach their goals? Point Maze.

    python benchmarks/open_loop_reach.py CKPT_DIR

For every cell of the maze as a goal, one deterministic achiever episode in the real maze (as
`eval_distances.py --rings` runs them), then the world model's open-loop prediction of the same
episode from its first observation with its actions (`report.figures.open_loop`: the prior's
mean after the first observation's sampled posterior). One JSON line per band of
`eval_distances.BAND` cells of maze distance from the start: the share of real episodes that
enter the goal's cell, the share of predicted paths that do, the share of real failures the
model predicts as successes, the mean distance between the real and the predicted position after
`HORIZONS` steps open loop and at the episode's last step, the same distance for the posterior
(every observation seen: the decoder's own error), and the share of predicted paths that go
through a wall (`cell_changes_through_walls`; real paths never do, which the script checks),
over the episode and within the achiever's imagination horizon. A model that is optimistic about
long paths predicts successes the maze refuses. Reads the directory only.
"""

from __future__ import annotations

import argparse
import functools
import json
from pathlib import Path

import numpy as np
import torch
from eval_distances import BAND, band_label, enters_cell

from peg.agent import Agent
from peg.config import Config
from peg.envs.pointmaze import MazeLayout, bfs_distances, load_layout
from peg.report.figures import open_loop
from peg.report.reproduction import git_commit
from peg.run.env_config import make_run_env
from peg.run.evaluate import goal_episodes, load_run

HORIZONS = (1, 5, 10, 15, 25)
"""Open-loop steps after the first observation at which the position error is reported."""


INSIDE = 0.2
"""How deep past a wall a path must get to count as through it: predicted positions are noisy by
about 0.1 (the 1-step error), and real paths slide along walls."""


def cell_distances(maze: MazeLayout) -> np.ndarray:
    """The maze distance between every two cells, (width, height, width, height); -1 where
    unconnected. Computed once per maze for `cell_changes_through_walls`."""
    return np.stack(
        [bfs_distances(maze, (x, y)) for x, y in np.ndindex(maze.width, maze.height)]
    ).reshape(maze.width, maze.height, maze.width, maze.height)


def cell_changes_through_walls(maze: MazeLayout, between: np.ndarray, path: np.ndarray) -> int:
    """How often positions `path` (T, 2) go through a wall (`between`: `cell_distances(maze)`).
    The path's cell follows it while each change is one the maze allows (the new cell's maze
    distance from the old equals their distance on the grid); a change through a wall counts, and
    moves the cell, once the path is `INSIDE` deep in the new cell, so noise along a wall does not
    count. Unlike the per-move check of `fitness_map.wall_crossings` (both ends of one move clear
    of the wall), it also counts a path that drifts through a wall in small moves or jumps across
    it."""
    cells = maze.cell_of(path)
    deep = (np.abs(path - cells) <= 0.5 - INSIDE).all(-1)
    crossings, current = 0, tuple(cells[0])
    for cell, inside in zip(map(tuple, cells), deep, strict=True):
        if cell == current:
            continue
        grid = abs(cell[0] - current[0]) + abs(cell[1] - current[1])
        through_wall = between[current + cell] != grid
        if through_wall and not inside:
            continue
        crossings += int(through_wall)
        current = cell
    return crossings


def real_episodes(
    cfg: Config, agent: Agent
) -> tuple[MazeLayout, np.ndarray, list[dict[str, np.ndarray]]]:
    """The maze, its reachable cells (N, 2) and one deterministic achiever episode to each (torch
    seeded with 0: the posterior is sampled while acting)."""
    torch.manual_seed(0)
    maze = load_layout(cfg.pointmaze.layout)
    cells = np.argwhere(maze.reachable).astype(np.float32)
    envs = [make_run_env(cfg) for _ in range(len(cells))]
    return maze, cells, goal_episodes(envs, agent, cells, np.random.default_rng(0))


def band_lines(
    agent: Agent,
    maze: MazeLayout,
    cells: np.ndarray,
    episodes: list[dict[str, np.ndarray]],
    horizon: int,
) -> list[dict[str, object]]:
    """The module's measures per band of maze distance, for `episodes` to `cells` predicted by
    `agent`'s world model (`horizon`: the achiever's imagination)."""
    key = agent.wm.spec.kind
    dist = bfs_distances(maze, maze.start_cell)
    walls = functools.partial(cell_changes_through_walls, maze, cell_distances(maze))
    # The posterior's first state is sampled, so the order of the calls matters: all the open-loop
    # predictions first (as before the posterior's error was reported), then the posteriors.
    preds = [open_loop(agent, ep, key, context=1)[:, :2].astype(np.float64) for ep in episodes]
    posteriors = [
        open_loop(agent, ep, key, context=len(ep[key]))[:, :2].astype(np.float64) for ep in episodes
    ]
    rows: dict[int, list[dict]] = {}
    for cell, ep, pred, posterior in zip(cells, episodes, preds, posteriors, strict=True):
        truth = ep["state"][:, :2].astype(np.float64)
        if walls(truth):
            raise SystemExit(f"a real episode toward {cell} went through a wall")
        rows.setdefault(int(dist[int(cell[0]), int(cell[1])]) // BAND, []).append(
            {
                "real": bool(enters_cell(maze, truth, cell)),
                "imagined": bool(enters_cell(maze, pred, cell)),
                "through_wall": walls(pred) > 0,
                "through_wall_early": walls(pred[: horizon + 1]) > 0,
                "error": np.linalg.norm(pred - truth, axis=-1),
                "posterior_error": float(np.linalg.norm(posterior - truth, axis=-1).mean()),
            }
        )
    lines = []
    for band, results in sorted(rows.items()):
        real, imagined, through_wall = (
            np.array([r[k] for r in results]) for k in ("real", "imagined", "through_wall")
        )
        errors = [r["error"] for r in results]
        failed = ~real
        by_horizon = {
            str(h): round(float(np.mean([e[h] for e in errors if len(e) > h])), 3)
            for h in HORIZONS
            if any(len(e) > h for e in errors)
        }
        lines.append(
            {
                "cells_from_start": band_label(band),
                "goals": len(results),
                "real_success": round(float(real.mean()), 3),
                "predicted_success": round(float(imagined.mean()), 3),
                "real_failures_predicted_as_successes": (
                    round(float(imagined[failed].mean()), 3) if failed.any() else None
                ),
                "final_position_error": round(float(np.mean([e[-1] for e in errors])), 3),
                "position_error_by_horizon": by_horizon,
                "posterior_position_error": round(
                    float(np.mean([r["posterior_error"] for r in results])), 3
                ),
                "predicted_paths_through_walls": round(float(through_wall.mean()), 3),
                "imagination_horizon": horizon,
                "predicted_paths_through_walls_within_it": round(
                    float(np.mean([r["through_wall_early"] for r in results])), 3
                ),
                "predicted_successes_through_walls": (
                    round(float(through_wall[imagined].mean()), 3) if imagined.any() else None
                ),
            }
        )
    return lines


def pooled(lines: list[dict], key: str) -> float:
    """The per-goal mean of `key` over the bands of `band_lines` (each band weighted by its
    goals)."""
    return sum(float(x[key]) * x["goals"] for x in lines) / sum(x["goals"] for x in lines)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("ckpt_dir", type=Path)
    ns = parser.parse_args()
    cfg, agent, state = load_run(ns.ckpt_dir)
    maze, cells, episodes = real_episodes(cfg, agent)
    commit = git_commit(Path(__file__).parent, ("src", "benchmarks"))
    steps = int(state["counters"]["env_steps"])
    for line in band_lines(agent, maze, cells, episodes, cfg.behavior.horizon):
        print(json.dumps({"env_steps": steps, **line, "commit": commit}))


if __name__ == "__main__":
    main()

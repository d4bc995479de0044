"""Per-goal diagnostics of a Point Maze run's latest checkpoint: the closest the deterministic
achiever gets to each evaluation goal (L2), and the lenient same-cell success beside the strict
0.15 rule.

Run: .venv/bin/python benchmarks/eval_distances.py RUN_DIR [--episodes N] [--rings]

``--rings`` measures the achiever's reach instead: every cell centre as a goal, grouped by its
maze (BFS) distance in cells from the start cell, one JSON line per distance.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from peg.agent import Agent
from peg.config import Config
from peg.envs.pointmaze import MazeLayout, bfs_distances, load_layout
from peg.run.env_config import make_run_env
from peg.run.evaluate import goal_episodes, load_run


def enters_cell(maze: MazeLayout, path: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Whether positions `path` (T, ..., 2) enter the cell of `goal` (..., 2) at any step."""
    return (maze.cell_of(path) == maze.cell_of(goal)[None]).all(-1).any(0)


def goal_diagnostics(cfg: Config, agent: Agent, goals: np.ndarray) -> dict[str, object]:
    """Deterministic achiever episodes toward `goals` (N, 2): closest approach and success rates."""
    maze = load_layout(cfg.pointmaze.layout)
    envs = [make_run_env(cfg) for _ in range(len(goals))]
    episodes = goal_episodes(envs, agent, goals, np.random.default_rng(0))
    closest = [
        float(np.linalg.norm(ep["state"] - g, axis=1).min())
        for ep, g in zip(episodes, goals, strict=True)
    ]
    same_cell = [
        bool(enters_cell(maze, ep["state"], g)) for ep, g in zip(episodes, goals, strict=True)
    ]
    return {
        "closest_per_goal": [round(d, 3) for d in closest],
        "success_strict_mean": float(np.mean([d < 0.15 for d in closest])),
        "success_same_cell_mean": float(np.mean(same_cell)),
        "within_1_mean": float(np.mean([d < 1.0 for d in closest])),
    }


def ring_rows(cfg: Config, agent: Agent, steps: int, episodes: int = 1) -> list[dict[str, object]]:
    """The reach measure: every cell centre as a goal (`episodes` each), grouped by its maze
    (BFS) distance in cells from the start cell, one row per distance. Seeds torch (the
    posterior is sampled while acting), so a checkpoint always gives the same rows."""
    torch.manual_seed(0)
    maze = load_layout(cfg.pointmaze.layout)
    dist = bfs_distances(maze, maze.start_cell)
    rows = []
    for d in range(int(dist.max()) + 1):
        cells = np.repeat(np.argwhere(dist == d).astype(np.float32), episodes, axis=0)
        row = {"env_steps": steps, "cells_from_start": d, "goals": len(cells)}
        rows.append({**row, **goal_diagnostics(cfg, agent, cells)})
    return rows


BAND = 3
"""Maze distances (cells from the start) per band in `by_band`."""


def band_label(band: int) -> str:
    """'6-8' for band 2: the maze distances the band holds."""
    return f"{band * BAND}-{band * BAND + BAND - 1}"


def band_means(values: np.ndarray, distances: np.ndarray) -> dict[int, float]:
    """The mean of per-cell `values` over the cells of each band of their maze `distances`."""
    bands = np.asarray(distances) // BAND
    return {int(b): float(np.asarray(values)[bands == b].mean()) for b in np.unique(bands)}


def by_band(rows: list[dict], width: int = BAND) -> dict[int, float]:
    """Same-cell success over every cell of each band of `width` distances of `ring_rows`
    output (band b holds distances b * width to b * width + width - 1)."""
    pooled: dict[int, list[float]] = {}
    for row in rows:
        band = pooled.setdefault(int(row["cells_from_start"]) // width, [0.0, 0.0])
        band[0] += float(row["success_same_cell_mean"]) * int(row["goals"])
        band[1] += int(row["goals"])
    return {b: hit / n for b, (hit, n) in sorted(pooled.items())}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("logdir", type=Path)
    parser.add_argument("--episodes", type=int, default=1, help="episodes per goal")
    parser.add_argument("--rings", action="store_true", help="every cell, by distance from start")
    ns = parser.parse_args()
    cfg, agent, state = load_run(ns.logdir)
    torch.manual_seed(0)  # the posterior is sampled while acting
    steps = int(state["counters"]["env_steps"])
    if not ns.rings:
        goals = np.repeat(make_run_env(cfg).eval_goals(), ns.episodes, axis=0)
        print(json.dumps({"env_steps": steps, **goal_diagnostics(cfg, agent, goals)}))
        return
    for row in ring_rows(cfg, agent, steps, ns.episodes):
        print(json.dumps(row))


if __name__ == "__main__":
    main()

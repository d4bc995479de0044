"""Per-goal diagnostics of a Point Maze run's latest checkpoint: the closest the deterministic
achiever gets to each evaluation goal (L2), and the lenient same-cell success beside the strict
0.15 rule.

Run: .venv/bin/python benchmarks/eval_distances.py RUN_DIR [--episodes N]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from peg.envs.pointmaze import cell_of
from peg.envs.registry import make_env
from peg.run.evaluate import goal_episodes, load_run


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("logdir", type=Path)
    parser.add_argument("--episodes", type=int, default=1, help="episodes per goal")
    ns = parser.parse_args()
    cfg, agent, state = load_run(ns.logdir)
    envs = [make_env(cfg.env) for _ in range(11)]
    goals = np.repeat(envs[0].eval_goals(), ns.episodes, axis=0)
    episodes = goal_episodes(envs, agent, goals, np.random.default_rng(0))
    closest = [
        float(np.linalg.norm(ep["state"] - g, axis=1).min())
        for ep, g in zip(episodes, goals, strict=True)
    ]
    same_cell = [
        bool((cell_of(ep["state"]) == cell_of(g[None])).all(1).any())
        for ep, g in zip(episodes, goals, strict=True)
    ]
    print(
        json.dumps(
            {
                "env_steps": int(state["counters"]["env_steps"]),
                "closest_per_goal": [round(d, 3) for d in closest],
                "success_strict_mean": float(np.mean([d < 0.15 for d in closest])),
                "success_same_cell_mean": float(np.mean(same_cell)),
                "within_1_mean": float(np.mean([d < 1.0 for d in closest])),
            }
        )
    )


if __name__ == "__main__":
    main()

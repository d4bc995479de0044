"""How far apart the encoder puts a run's evaluation goals: python benchmarks/goal_spread.py RUN...

For each run's latest checkpoint: the encoder embeddings of the environment's evaluation goal
observations (images in pixel envs), their mean absolute value, and their standard deviation
across goals averaged over dimensions. A spread near 0 next to the magnitude means the
achiever is given nearly the same goal input for every goal. One JSON line per run.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from peg.envs.registry import make_env
from peg.run.evaluate import load_run


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("runs", type=Path, nargs="+")
    for run in parser.parse_args().runs:
        cfg, agent, state = load_run(run)
        env = make_env(cfg.env)
        goals = np.stack([env.goal_observation(g) for g in env.eval_goals()])
        embed = agent.encode_goal(goals)
        row = {
            "run": str(run),
            "env_steps": int(state["counters"]["env_steps"]),
            "embed_dim": int(embed.shape[-1]),
            "mean_abs": round(float(embed.abs().mean()), 4),
            "spread_across_goals": round(float(embed.std(0).mean()), 4),
        }
        print(json.dumps(row))


if __name__ == "__main__":
    main()

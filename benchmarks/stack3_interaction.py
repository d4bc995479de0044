"""What 3-Block Stack runs did to the cubes, from their replay files.

    python benchmarks/stack3_interaction.py OUT.png LABEL=RUN_DIR... [--json OUT.json]
        [--random STEPS] [--window EPISODES]

Long before any goal is reached, a run's replay tells whether the agent touches the cubes at all.
For each episode (from its states, in metres): ``moved``, some cube ends up more than 2 cm from
where the episode started it at some step; ``held``, some cube stays more than 2 cm above resting
height (in the gripper or on another cube) for 10 steps in a row (0.4 s: random actions toss
cubes up for a step or a few); per goal group (``pick``, ``towers2``, ``towers3``), the closest
approach to any goal of the group under the success rule (the largest of the four grip-point and
cube distances, minimised over steps; success is below 0.03 m); and the mean height above rest
of the cubes of the episode's own goal (a physical state rests its cubes on the table, on each
other or in the gripper; points drawn uniformly in the 14-d goal box float 0.14 m up on average).

The figure shows the fraction of episodes that hold a cube up over a sliding window, and the best
approach so far, against env steps. Each run's ``success_rate`` is, per group, the mean over its
goals of the fraction of episodes that met the goal at some step (evaluation's rule; for training
episodes the goal they chased is ignored). ``--random STEPS`` adds uniformly random actions from
reset: its ``success_rate`` is the success of a random policy (its goal height is that of the one
fixed goal it was given, meaningless). Prints one JSON object per run.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from peg.envs.stack3 import (
    BLOCK_HALF,
    SUCCESS_DISTANCE,
    TABLE_TOP,
    denormalize,
    goal_error,
    object_positions,
)
from peg.envs.stack3_goals import GOAL_GROUPS, eval_goals
from peg.report.figures import labelled_episodes, save_figure_and_rows

MOVED_M = 0.02
LIFTED_M = 0.02
HELD_STEPS = 10
REST_Z = TABLE_TOP + BLOCK_HALF


def episode_interaction(
    states: np.ndarray, goal: np.ndarray, goals: np.ndarray
) -> dict[str, object]:
    """Interaction of one episode's normalised states (T, 14) with the cubes, the mean height of
    its own `goal`'s cubes above rest, and its closest approach (metres, under the success rule)
    to each evaluation goal of `goals` (G, 14)."""
    objects = object_positions(denormalize(states))  # (T, 4, 3): grip point, three cubes
    cubes = objects[:, 1:]
    shift = np.linalg.norm(cubes - cubes[0], axis=-1)
    up = cubes[..., 2] - REST_Z > LIFTED_M  # (T, 3)
    worst = goal_error(states[:, None], goals[None])  # (T, G)
    return {
        "goal_height": float((object_positions(denormalize(goal))[1:, 2] - REST_Z).mean()),
        "moved": bool(shift.max() > MOVED_M),
        "held": longest_run(up) >= HELD_STEPS,
        "approach": worst.min(0),
    }


def longest_run(flags: np.ndarray) -> int:
    """The longest run of consecutive True values along axis 0 of (T, N) flags, over all N."""
    best = 0
    for column in flags.T:
        edges = np.diff(np.concatenate([[0], column.astype(int), [0]]))
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        best = max(best, int((ends - starts).max(initial=0)))
    return best


def interaction_curve(episodes: Iterable[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Per episode in order: env steps so far, moved, held, its goal's cube height and the
    closest approach (metres) to each of the 15 goals (episodes, 15)."""
    goals = eval_goals()
    steps, moved, held, approach, goal_height = [], [], [], [], []
    total = 0
    for ep in episodes:
        row = episode_interaction(ep["state"], ep["goal"], goals)
        total += len(ep["action"]) - 1
        steps.append(total)
        moved.append(row["moved"])
        held.append(row["held"])
        approach.append(row["approach"])
        goal_height.append(row["goal_height"])
    return {
        "steps": np.asarray(steps),
        "moved": np.asarray(moved),
        "held": np.asarray(held),
        "approach": np.asarray(approach).reshape(-1, len(goals)),
        "goal_height": np.asarray(goal_height),
    }


def group_means(per_goal: np.ndarray) -> dict[str, np.ndarray]:
    """Per goal group, the mean over its goals of (..., 15) values."""
    return {name: per_goal[..., list(idx)].mean(-1) for name, idx in GOAL_GROUPS.items()}


def sliding_mean(flags: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last `window` values (fewer at the start)."""
    sums = np.cumsum(np.concatenate([[0.0], flags.astype(float)]))
    end = np.arange(1, len(flags) + 1)
    start = np.maximum(end - window, 0)
    return (sums[end] - sums[start]) / (end - start)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("out", type=Path)
    parser.add_argument("runs", nargs="*", help="LABEL=RUN_DIR")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--random", type=int, default=0, metavar="STEPS")
    parser.add_argument("--window", type=int, default=20, metavar="EPISODES")
    ns = parser.parse_args()
    sources = labelled_episodes(ns.runs, "stack3", ns.random)
    fig, (ax_touch, ax_best) = plt.subplots(1, 2, figsize=(10, 3.6))
    rows = []
    for i, (label, episodes) in enumerate(sources):
        curve = interaction_curve(episodes)
        steps = curve["steps"]
        if not len(steps):
            continue
        colour = f"C{i}"
        ax_touch.plot(steps, sliding_mean(curve["held"], ns.window), color=colour, label=label)
        best = np.minimum.accumulate(curve["approach"], axis=0)
        best_group = {name: best[:, list(idx)].min(-1) for name, idx in GOAL_GROUPS.items()}
        for name, style in zip(GOAL_GROUPS, ("-", "--", ":"), strict=True):
            ax_best.plot(steps, best_group[name], color=colour, ls=style)
        hits = group_means((curve["approach"] < SUCCESS_DISTANCE).mean(0))
        rows.append(
            {
                "run": label,
                "env_steps": int(steps[-1]),
                "episodes": len(steps),
                "moved": float(curve["moved"].mean()),
                "held": float(curve["held"].mean()),
                "held_last_window": float(curve["held"][-ns.window :].mean()),
                "goal_cube_height_m_last_window": round(
                    float(curve["goal_height"][-ns.window :].mean()), 4
                ),
                "best_approach_m": {k: round(float(v[-1]), 4) for k, v in best_group.items()},
                "success_rate": {k: round(float(v), 4) for k, v in hits.items()},
            }
        )
        print(json.dumps(rows[-1]))
    ax_touch.set_title(f"a cube held up (gripper or stacked), last {ns.window} episodes")
    ax_touch.set_ylim(0, 1.02)
    ax_best.set_title("closest approach so far: pick (-), 2-tower (--), 3-tower (:)")
    ax_best.axhline(SUCCESS_DISTANCE, color="k", lw=0.8, alpha=0.5)
    ax_best.set_ylabel("metres (success < 0.03)")
    for ax in (ax_touch, ax_best):
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    ax_touch.legend(fontsize=8)
    fig.tight_layout()
    save_figure_and_rows(fig, ns.out, rows, ns.json)


if __name__ == "__main__":
    main()

"""Point Maze exploration coverage of run directories, from their replay files.

    python benchmarks/maze_coverage.py OUT.png LABEL=RUN_DIR... [--json OUT.json] [--random STEPS]

Coverage after n env steps = the fraction of the maze's cells that some replay state of the
first n steps lies in (prefill included). The maze is the runs' own (``pointmaze.layout`` of
their config.yaml: the shipped 10x10 maze, or a layout file); all runs must share one. Runs with
the same LABEL prefix before ``-s`` (e.g. ``peg-s0``, ``peg-s1``) are drawn in one colour.
``--random STEPS`` adds the baseline of uniformly random actions for STEPS env steps (the
prefill's episodes, from reset, no agent) on that maze: an agent whose curve lies on it explores
no better than chance. Prints one JSON object per run: its
env steps, final coverage and coverage at the `--at` steps.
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

from peg.envs.pointmaze import MazeLayout, load_layout
from peg.report.figures import labelled_episodes, save_figure_and_rows
from peg.run.rundir import load_saved_config


def coverage_curve(
    episodes: Iterable[dict[str, np.ndarray]], maze: MazeLayout
) -> tuple[np.ndarray, np.ndarray]:
    """(env steps, fraction of the maze's cells visited so far) after each episode, in order."""
    seen = np.zeros((maze.width, maze.height), bool)
    steps, covered, total = [], [], 0
    for ep in episodes:
        cells = maze.cell_of(ep["state"][:, :2])
        seen[cells[:, 0], cells[:, 1]] = True
        total += len(ep["action"]) - 1
        steps.append(total)
        covered.append(seen.mean())
    return np.asarray(steps), np.asarray(covered)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("out", type=Path)
    parser.add_argument("runs", nargs="+", help="LABEL=RUN_DIR")
    parser.add_argument("--at", type=int, nargs="*", default=[5000, 10000, 15000, 20000])
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--random", type=int, default=0, metavar="STEPS")
    ns = parser.parse_args()
    rows = []
    fig, ax = plt.subplots(figsize=(6, 3.6))
    colours: dict[str, str] = {}
    layouts = set()
    for item in ns.runs:
        cfg = load_saved_config(Path(item.split("=", 1)[1]))
        layouts.add(None if cfg is None else cfg.pointmaze.layout)
    if len(layouts) > 1:
        parser.error(f"the runs are on different mazes: {sorted(map(str, layouts))}")
    layout = layouts.pop()
    maze = load_layout(layout)
    kwargs = {} if layout is None else {"layout": layout}
    sources = labelled_episodes(ns.runs, "pointmaze", ns.random, **kwargs)
    for label, episodes in sources:
        steps, cov = coverage_curve(episodes, maze)
        group = label.split("-s")[0]
        colour = colours.setdefault(group, f"C{len(colours)}")
        ax.plot(
            steps,
            cov,
            color=colour,
            label=group if group not in ax.get_legend_handles_labels()[1] else None,
        )
        at = {
            str(s): float(cov[np.searchsorted(steps, s)])
            for s in ns.at
            if len(steps) and s <= steps[-1]
        }
        rows.append(
            {
                "run": label,
                "env_steps": int(steps[-1]) if len(steps) else 0,
                "coverage": float(cov[-1]) if len(cov) else 0.0,
                "coverage_at": at,
            }
        )
        print(json.dumps(rows[-1]))
    ax.set_xlabel("env steps")
    ax.set_ylabel(f"fraction of the {maze.width * maze.height} maze cells visited")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure_and_rows(fig, ns.out, rows, ns.json)


if __name__ == "__main__":
    main()

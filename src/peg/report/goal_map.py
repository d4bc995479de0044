"""Goal-picker maps (paper Figure 9): chosen goals and reached positions over training."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from peg.envs.pointmaze import HIGH, LOW, PointMazeCore
from peg.report.figures import episode_files, read_episode_file


def goals_and_reached(
    logdir: Path, max_episodes: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per training episode on disk: its goal, its final position and its episode index;
    `max_episodes`: at most that many, evenly spaced over training.

    Reads the episode files only (never cleans up or renames), so it is safe on a live run;
    files that cannot be read (one being written) are left out."""
    files = episode_files(Path(logdir) / "replay")
    if max_episodes is not None and len(files) > max_episodes:
        files = [files[i] for i in np.linspace(0, len(files) - 1, max_episodes).astype(int)]
    goals, reached, index = [], [], []
    for i, path in files:
        ep = read_episode_file(path)
        if ep is None or "state" not in ep or "goal" not in ep:
            continue
        goals.append(np.asarray(ep["goal"]).reshape(-1)[:2])
        reached.append(ep["state"][-1, :2])
        index.append(i)
    return (
        np.asarray(goals).reshape(-1, 2),
        np.asarray(reached).reshape(-1, 2),
        np.asarray(index, dtype=int),
    )


def plot_goal_maps(
    runs: dict[str, Path], out: Path, windows: int = 4, max_episodes: int | None = None
) -> Path:
    """One row per run, one column per training-time window: goals (crosses) and final
    positions (dots) of that window's episodes on the Point Maze map (at most `max_episodes`
    of each run, evenly spaced)."""
    core = PointMazeCore()
    background = core.background(256)
    fig, axes = plt.subplots(
        len(runs), windows, figsize=(3 * windows, 3.1 * len(runs)), squeeze=False
    )
    for row, (label, logdir) in zip(axes, runs.items(), strict=True):
        goals, reached, index = goals_and_reached(logdir, max_episodes)
        for ax, chunk in zip(row, _windows(len(index), windows), strict=True):
            ax.imshow(background, extent=(LOW, HIGH, LOW, HIGH))
            ax.scatter(*reached[chunk].T, s=6, c="tab:red", alpha=0.5, label="reached")
            ax.scatter(*goals[chunk].T, s=14, c="tab:blue", marker="x", label="goal")
            ax.set_xticks([])
            ax.set_yticks([])
            if len(chunk):
                ax.set_title(f"{label}: episodes {index[chunk[0]]}-{index[chunk[-1]]}", fontsize=8)
        row[0].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def _windows(n: int, count: int) -> Sequence[np.ndarray]:
    return np.array_split(np.arange(n), count)

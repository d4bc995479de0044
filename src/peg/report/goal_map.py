"""Goal-picker maps (paper Figure 9): chosen goals and reached positions over training."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from peg.report.figures import episode_files, read_episode_file

MAP_SIZE = 256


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


def run_map(logdir: Path, size: int = MAP_SIZE) -> tuple[np.ndarray, tuple]:
    """The top-down map (image, extent) of the env of the run in `logdir`, made from its saved
    config (`GoalEnv.position_map`: a Point Maze run's own layout)."""
    from peg.errors import RunDirError
    from peg.run.env_config import make_run_env
    from peg.run.rundir import load_saved_config

    cfg = load_saved_config(Path(logdir))
    if cfg is None:
        raise RunDirError(f"{str(logdir)!r} has no config.yaml")
    env = make_run_env(cfg)
    try:
        found = env.position_map(size)
    finally:
        env.close()
    if found is None:
        raise RunDirError(f"env {cfg.env!r} of {str(logdir)!r} has no x-y map")
    return found


def plot_goal_maps(
    runs: dict[str, Path], out: Path, windows: int = 4, max_episodes: int | None = None
) -> Path:
    """One row per run, one column per training-time window: goals (crosses) and final
    positions (dots) of that window's episodes on the run's own map (`run_map`: its Point Maze
    layout), at most `max_episodes` of each run, evenly spaced."""
    fig, axes = plt.subplots(
        len(runs), windows, figsize=(3 * windows, 3.1 * len(runs)), squeeze=False
    )
    for row, (label, logdir) in zip(axes, runs.items(), strict=True):
        background, extent = run_map(logdir)
        goals, reached, index = goals_and_reached(logdir, max_episodes)
        for ax, chunk in zip(row, _windows(len(index), windows), strict=True):
            ax.imshow(background, extent=extent)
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

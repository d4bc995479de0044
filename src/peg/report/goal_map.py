"""Goal-picker maps (paper Figure 9): chosen goals and where the achiever got to, over training."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from peg.report.figures import episode_files, episode_length, read_episode_file

MAP_SIZE = 256
GOAL_MAP_WINDOW = 5_000
"""Env steps of training episodes shown at each step of `plot_goal_maps(at_steps=...)`
(100 Point Maze episodes)."""


@dataclass(frozen=True)
class GoalEpisodes:
    """Training episodes of a run: per episode its goal, the position where the achiever handed
    over to the explorer (`reached`), its file index and the env steps at its end."""

    goal: np.ndarray
    reached: np.ndarray
    index: np.ndarray
    env_steps: np.ndarray


def episode_ends(logdir: Path) -> list[tuple[int, Path, int]]:
    """(index, path, env steps at the episode's end) of every episode file of a run, in order;
    the steps add up the lengths in the file names (ep-INDEX-LENGTH.npz), so no file is read."""
    ends, steps = [], 0
    for index, path in episode_files(Path(logdir) / "replay"):
        steps += episode_length(path)
        ends.append((index, path, steps))
    return ends


def hand_over_position(episode: dict[str, np.ndarray]) -> np.ndarray:
    """The x-y position where the achiever gave way to the explorer: the state the explorer's
    first action was taken from (row t's `achiever` flag names who took the action that led to
    row t); the final state when the achiever acted throughout, did not start the episode, or
    the episode has no `achiever` flags."""
    states = episode["state"]
    achiever = episode.get("achiever")
    if achiever is not None and achiever[0] and not achiever.all():
        return states[int(np.argmin(achiever)) - 1, :2]
    return states[-1, :2]


def read_goal_episodes(ends: Sequence[tuple[int, Path, int]]) -> GoalEpisodes:
    """The goals and hand-over positions of these episodes (from `episode_ends`).

    Reads the episode files only (never cleans up or renames), so it is safe on a live run;
    files that cannot be read (one being written) are left out."""
    goals, reached, index, steps = [], [], [], []
    for i, path, end in ends:
        ep = read_episode_file(path)
        if ep is None or "state" not in ep or "goal" not in ep:
            continue
        goals.append(np.asarray(ep["goal"]).reshape(-1)[:2])
        reached.append(hand_over_position(ep))
        index.append(i)
        steps.append(end)
    return GoalEpisodes(
        np.asarray(goals).reshape(-1, 2),
        np.asarray(reached).reshape(-1, 2),
        np.asarray(index, dtype=int),
        np.asarray(steps, dtype=np.int64),
    )


def goals_and_reached(logdir: Path, max_episodes: int | None = None) -> GoalEpisodes:
    """Every training episode of the run in `logdir`, or at most `max_episodes` evenly spaced
    over training."""
    return read_goal_episodes(_evenly_spaced(episode_ends(logdir), max_episodes))


def _evenly_spaced(items: list, count: int | None) -> list:
    if count is None or len(items) <= count:
        return items
    return [items[i] for i in np.linspace(0, len(items) - 1, count).astype(int)]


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
    runs: dict[str, Path],
    out: Path,
    windows: int = 4,
    max_episodes: int | None = None,
    at_steps: Sequence[int] | None = None,
    window_steps: int = GOAL_MAP_WINDOW,
) -> Path:
    """One row per run on the run's own map (`run_map`: its Point Maze layout): goals (crosses)
    and hand-over positions (dots) of its training episodes.

    Columns: with `at_steps`, the episodes of the `window_steps` env steps up to each of those
    steps (a run that has not got there yet shows an empty map saying so); otherwise `windows`
    equal windows of training time over at most `max_episodes` episodes, evenly spaced."""
    columns = len(at_steps) if at_steps is not None else windows
    maps = [run_map(logdir) for logdir in runs.values()]  # raises before a figure is open
    fig, axes = plt.subplots(
        len(runs), columns, figsize=(3 * columns, 3.1 * len(runs)), squeeze=False
    )
    for row, (label, logdir), (background, extent) in zip(axes, runs.items(), maps, strict=True):
        ends = episode_ends(logdir)
        panels: list[tuple[GoalEpisodes | None, str]] = []
        if at_steps is not None:
            total = ends[-1][2] if ends else 0
            for step in at_steps:
                if total < step:
                    panels.append((None, f"{label}: not at {step:,} env steps yet"))
                    continue
                shown = [e for e in ends if step - window_steps < e[2] <= step]
                title = f"{label}: env steps {max(step - window_steps, 0):,}-{step:,}"
                panels.append((read_goal_episodes(shown), title))
        else:
            spaced = _evenly_spaced(ends, max_episodes)
            for part in np.array_split(np.arange(len(spaced)), windows):
                chunk = [spaced[i] for i in part]
                title = f"{label}: episodes {chunk[0][0]}-{chunk[-1][0]}" if chunk else ""
                panels.append((read_goal_episodes(chunk) if chunk else None, title))
        for ax, (found, title) in zip(row, panels, strict=True):
            ax.imshow(background, extent=extent)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(title, fontsize=8)
            if found is not None and len(found.index):
                ax.scatter(*found.reached.T, s=6, c="tab:red", alpha=0.5, label="hand-over")
                ax.scatter(*found.goal.T, s=14, c="tab:blue", marker="x", label="goal")
        drawn = [ax for ax in row if ax.collections]
        if drawn:
            drawn[0].legend(fontsize=6, loc="upper right", framealpha=0.6)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out

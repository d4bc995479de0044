"""Success curves of run directories against env steps and wall-clock time, one run or the
seeds of each group with a bootstrap band."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from peg.run.logger import read_metrics


def eval_curve(logdir: Path) -> dict[str, list[float]]:
    """Evaluation events of a run: env steps, wall-clock hours, mean and per-goal success."""
    events = [e for e in read_metrics(Path(logdir) / "metrics.jsonl") if "eval/success_mean" in e]
    goals = sorted(
        {k for e in events for k in e if k.startswith("eval/success/goal_")},
        key=lambda k: int(k.rsplit("_", 1)[1]),
    )
    return {
        "steps": [e["step"] for e in events],
        "hours": [e.get("time/elapsed", float("nan")) / 3600 for e in events],
        "success_mean": [e["eval/success_mean"] for e in events],
        **{
            g.removeprefix("eval/success/"): [e.get(g, float("nan")) for e in events] for g in goals
        },
    }


def plot_success(runs: dict[str, Path], out: Path, highlight_goal: str | None = None) -> Path:
    """Mean success (and one highlighted goal, dashed) against env steps and wall-clock hours."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for label, logdir in runs.items():
        c = eval_curve(logdir)
        for ax, x in zip(axes, ("steps", "hours"), strict=True):
            (line,) = ax.plot(c[x], c["success_mean"], marker=".", label=f"{label}: mean")
            if highlight_goal and highlight_goal in c:
                ax.plot(
                    c[x],
                    c[highlight_goal],
                    ls="--",
                    color=line.get_color(),
                    label=f"{label}: {highlight_goal}",
                )
    axes[0].set_xlabel("env steps")
    axes[1].set_xlabel("wall-clock hours")
    axes[0].set_ylabel("success")
    for ax in axes:
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


# ------------------------------------------------------------------- over seeds, per group
def over_seeds(
    curves: list[dict[str, list[float]]], x: str, y: str
) -> tuple[np.ndarray, np.ndarray] | None:
    """Curves of several seeds on one x grid: the x values of any seed up to where every seed
    got (linear interpolation between evaluations). Returns (grid, values of shape (seeds,
    len(grid))), or None when a seed has no evaluation or the key `y`."""
    pairs = []
    for c in curves:
        if y not in c or not c["steps"]:
            return None
        xs, ys = np.asarray(c[x], float), np.asarray(c[y], float)
        keep = np.isfinite(xs) & np.isfinite(ys)
        if not keep.any():
            return None
        order = np.argsort(xs[keep], kind="stable")
        pairs.append((xs[keep][order], ys[keep][order]))
    end = min(xs[-1] for xs, _ in pairs)
    grid = np.unique(np.concatenate([xs[xs <= end] for xs, _ in pairs]))
    return grid, np.stack([np.interp(grid, xs, ys) for xs, ys in pairs])


def _time_unit(groups: dict[str, list[dict[str, list[float]]]]) -> tuple[str, float]:
    """Hours, or minutes or seconds for short runs: (axis label, factor from hours)."""
    longest = max(
        (
            max(h for h in c["hours"] if np.isfinite(h))
            for cs in groups.values()
            for c in cs
            if any(np.isfinite(h) for h in c["hours"])
        ),
        default=0.0,
    )
    if longest >= 1:
        return "wall-clock hours", 1.0
    return ("wall-clock minutes", 60.0) if longest >= 1 / 60 else ("wall-clock seconds", 3600.0)


def _band(ax, groups: dict[str, list[dict[str, list[float]]]], x: str, y: str, scale: float):
    from peg.report.stats import aggregate

    for i, (label, curves) in enumerate(groups.items()):
        got = over_seeds(curves, x, y)
        if got is None:
            continue
        grid, values = got
        est = aggregate(values)
        color = f"C{i % 10}"
        name = f"{label} ({est.statistic}, {est.seeds} seed{'s' * (est.seeds > 1)})"
        ax.plot(
            grid * scale, est.point, color=color, marker="." if len(grid) < 30 else None, label=name
        )
        if est.low is not None:
            ax.fill_between(grid * scale, est.low, est.high, color=color, alpha=0.2, lw=0)


def plot_groups(
    groups: dict[str, list[dict[str, list[float]]]], out: Path, title: str = ""
) -> Path:
    """Mean success per group against env steps and wall-clock time: the mean (IQM from 4
    seeds) over seeds with a 95 % bootstrap band."""
    unit, scale = _time_unit(groups)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    _band(axes[0], groups, "steps", "success_mean", 1.0)
    _band(axes[1], groups, "hours", "success_mean", scale)
    axes[0].set_xlabel("env steps")
    axes[1].set_xlabel(unit)
    axes[0].set_ylabel("mean success over goals")
    for ax in axes:
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper left")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def plot_per_goal(
    groups: dict[str, list[dict[str, list[float]]]], out: Path, title: str = ""
) -> Path:
    """One panel per evaluation goal: success per group against env steps, with bands."""
    goals = sorted(
        {k for cs in groups.values() for c in cs for k in c if k.startswith("goal_")},
        key=lambda k: int(k.rsplit("_", 1)[1]),
    )
    cols = min(4, max(1, len(goals)))
    rows = max(1, -(-len(goals) // cols))
    fig, axes = plt.subplots(
        rows, cols, figsize=(3.2 * cols, 2.4 * rows), squeeze=False, sharex=True, sharey=True
    )
    for ax, goal in zip(axes.flat, goals, strict=False):
        _band(ax, groups, "steps", goal, 1.0)
        ax.set_title(goal.replace("_", " "), fontsize=8)
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(goals) :]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, fontsize=7, loc="lower center", ncol=min(3, len(labels)))
    fig.suptitle(title or "success per goal against env steps", fontsize=10)
    fig.tight_layout(rect=(0, 0.04 + 0.02 * (len(labels) // 3), 1, 1))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out

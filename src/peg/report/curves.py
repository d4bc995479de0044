"""Success curves of run directories against env steps and wall-clock time."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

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

"""The reproduction table (docs/results/reproduction.csv): one row per success measurement, ours
(`source` peg, from `peg eval --episodes N` of a run's checkpoint) and the paper's (`source`
paper, read off the original's figure), and the figure that draws both on the same axes."""

from __future__ import annotations

import csv
import platform
import shutil
import subprocess
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from peg.errors import PegError

COLUMNS = (
    "env",
    "method",
    "seed",
    "env_steps",
    "success_mean",
    "episodes_per_goal",
    "source",
    "commit",
    "machine",
)
SOURCES = ("peg", "paper")
Row = dict[str, str]
MILESTONE = 50_000
"""Our rows are measured once per this many env steps (the paper's points lie on this grid)."""


def read_rows(path: Path) -> list[Row]:
    """The rows of a reproduction table, checked: the header is COLUMNS and every number parses."""
    path = Path(path)
    if not path.is_file():
        raise PegError(f"{str(path)!r} is not a file (expected a reproduction table, CSV)")
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        if tuple(reader.fieldnames or ()) != COLUMNS:
            raise PegError(f"{path}: header is {reader.fieldnames}, expected {list(COLUMNS)}")
        rows = list(reader)
    for line, row in enumerate(rows, 2):
        if row["source"] not in SOURCES:
            raise PegError(f"{path}:{line}: source {row['source']!r}, expected one of {SOURCES}")
        try:
            int(row["env_steps"]), float(row["success_mean"])
        except ValueError as e:
            raise PegError(f"{path}:{line}: env_steps or success_mean is not a number") from e
    return rows


def append_row(path: Path, row: Row) -> None:
    """Append one row (the header first when the file is new)."""
    path = Path(path)
    new = not path.exists() or path.stat().st_size == 0
    with path.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS, lineterminator="\n")
        if new:
            writer.writeheader()
        writer.writerow({k: row.get(k, "") for k in COLUMNS})


def curve(rows: list[Row], env: str, method: str, source: str) -> tuple[np.ndarray, np.ndarray]:
    """(env steps, mean success over the rows at each step) of one env, method and source."""
    by_step: dict[int, list[float]] = {}
    for row in rows:
        if (row["env"], row["method"], row["source"]) == (env, method, source):
            by_step.setdefault(int(row["env_steps"]), []).append(float(row["success_mean"]))
    steps = np.array(sorted(by_step), dtype=float)
    return steps, np.array([np.mean(by_step[int(s)]) for s in steps])


def paper_at(rows: list[Row], env: str, method: str, step: int) -> float | None:
    """The paper's success at `step`: linear between its points; before its first point that
    point's value only when it is 0 (success starts at 0); None without points or past them."""
    steps, values = curve(rows, env, method, "paper")
    if not len(steps) or step > steps[-1] or (step < steps[0] and values[0] != 0):
        return None
    return float(np.interp(step, steps, values))


def milestones(
    rows: list[Row], every: int = MILESTONE
) -> dict[tuple[str, str, str], dict[int, Row]]:
    """Our (`peg`) rows by (env, method, seed), then by the multiple M of `every` env steps each
    was measured past: the first row in [M, M + every) (the checkpoint after the milestone)."""
    out: dict[tuple[str, str, str], dict[int, Row]] = {}
    for row in sorted((r for r in rows if r["source"] == "peg"), key=lambda r: int(r["env_steps"])):
        at = out.setdefault((row["env"], row["method"], row["seed"]), {})
        at.setdefault(int(row["env_steps"]) // every * every, row)
    return out


def paper_final(rows: list[Row], env: str, method: str) -> tuple[int, float] | None:
    """(last step, value) of the paper's points for (env, method), or None."""
    steps, values = curve(rows, env, method, "paper")
    return (int(steps[-1]), float(values[-1])) if len(steps) else None


# ------------------------------------------------------------------------ one measured row
def git_commit(where: Path, dirty_paths: Sequence[str] = ()) -> str:
    """The short commit of the repository holding `where` ('' outside one), with '+' when any
    of `dirty_paths` (top-level paths such as 'src') has uncommitted changes."""
    git = ["git", "-C", str(where)]
    try:
        head = subprocess.run(
            [*git, "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        if not dirty_paths:
            return head
        changed = subprocess.run(
            [*git, "status", "--porcelain", "-uno", *(f":/{p}" for p in dirty_paths)],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""
    return head + ("+" if changed else "")


def machine() -> str:
    """lscpu's model name (platform.processor() without lscpu), plus the GPU when one is used."""
    name = ""
    if shutil.which("lscpu"):
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        name = next(
            (ln.split(":", 1)[1].strip() for ln in out.splitlines() if ln.startswith("Model name")),
            "",
        )
    name = name or platform.processor() or platform.machine()
    import torch

    if torch.cuda.is_available():
        name += f" + {torch.cuda.get_device_name(0)}"
    return name


def run_identity(logdir: Path) -> Row:
    """The env, method and seed that a run's reproduction rows carry, from its config.yaml."""
    from peg import config as config_lib
    from peg.report.collect import flatten, method_label
    from peg.run.rundir import load_saved_config

    cfg = load_saved_config(Path(logdir))
    if cfg is None:
        raise PegError(f"{str(logdir)!r} has no config.yaml (not a run directory)")
    method = method_label(flatten(config_lib.to_dict(cfg)))
    return {"env": cfg.env, "method": method, "seed": str(cfg.seed)}


def measure_row(logdir: Path, episodes: int, seed: int = 0) -> Row:
    """Evaluate a run's latest checkpoint with `episodes` per goal: its reproduction row."""
    from peg.run.evaluate import evaluate_run

    result = evaluate_run(Path(logdir), episodes, seed)
    return {
        **run_identity(logdir),
        "env_steps": str(result["env_steps"]),
        "success_mean": f"{float(result['success_mean']):.4f}",
        "episodes_per_goal": str(episodes),
        "source": "peg",
        "commit": git_commit(Path(__file__).parent),
        "machine": machine(),
    }


# ---------------------------------------------------------------------------------- figure
def plot_reproduction(rows: list[Row], out: Path) -> list[Path]:
    """One figure per environment, `out/reproduction_ENV.png`: the paper's points (dashed) and
    ours (each seed a dot, the mean over seeds a line) of every method, on the same axes."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for env in dict.fromkeys(r["env"] for r in rows):
        methods = list(dict.fromkeys(r["method"] for r in rows if r["env"] == env))
        fig, ax = plt.subplots(figsize=(7, 4))
        for i, method in enumerate(methods):
            color = f"C{i % 10}"
            steps, values = curve(rows, env, method, "paper")
            if len(steps):
                ax.plot(steps, values, "--o", color=color, ms=3, label=f"{method}: paper")
            ours = [r for r in rows if (r["env"], r["method"], r["source"]) == (env, method, "peg")]
            if ours:
                ax.scatter(
                    [int(r["env_steps"]) for r in ours],
                    [float(r["success_mean"]) for r in ours],
                    color=color,
                    s=10,
                    alpha=0.5,
                )
                steps, values = curve(rows, env, method, "peg")
                seeds = len({r["seed"] for r in ours})
                label = f"{method}: ours (mean of {seeds} seed{'s' * (seeds > 1)})"
                ax.plot(steps, values, "-s", color=color, lw=2, ms=4, label=label)
        ax.set_xlabel("env steps")
        ax.set_ylabel("mean success over the evaluation goals")
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlim(left=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
        ax.set_title(f"{env}: peg against the paper", fontsize=10)
        fig.tight_layout()
        path = out / f"reproduction_{env}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written

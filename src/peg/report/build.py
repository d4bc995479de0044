"""`peg report`: report.html and its PNG figures for run and sweep directories.

Reads run directories only (config.yaml, metrics.jsonl, figures/, the replay files), so it can
be regenerated while the runs go on; with `draw_figures` it first draws the missing per-run
figures as `peg figures` does (into each run's figures/). Everything the page shows lies in
the output directory beside report.html.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from peg.errors import PegError
from peg.report import html as h
from peg.report.collect import Group, Run, find_runs, group_runs
from peg.report.curves import plot_groups, plot_per_goal
from peg.report.published import SOURCE, published
from peg.report.stats import IQM_MIN_SEEDS, aggregate
from peg.sweep import read_sweep

MAX_PLOTTED = 8
"""Groups drawn in one curve figure (the best by final success); the tables list all."""
RUN_FIGURES = (
    ("final_states.png", "final states of the deterministic achiever, one per evaluation goal"),
    ("open_loop.png", "open-loop world-model prediction of a replay episode"),
    ("memory.png", "replay bytes per env step"),
)
GOAL_MAP_ENVS = ("pointmaze", "pointmaze-pixel")
"""Envs whose goals and states begin with x-y on a map (`GoalEnv.position_map`); `gym:ID` runs
have one too when their goals have two dimensions or more."""
GOAL_MAP_EPISODES = 400
"""Episodes read per run for its goal map, evenly spaced (a 600k-step run has 12,000)."""


# --------------------------------------------------------------------------------- numbers
def final_estimate(group: Group) -> Any:
    """The group's final success over seeds (each seed's last evaluation), or None."""
    finals = [r.final[1] for r in group.runs if r.final is not None]
    return aggregate(np.asarray(finals)) if finals else None


def _fmt(value: float | None) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return f"{value:.3f}"


def _ci(est) -> str:
    if est is None:
        return "-"
    point = f"{float(est.point):.3f}"
    if est.low is None:
        return f"{point} (1 seed, no CI)"
    return f"{point} [{float(est.low):.3f}, {float(est.high):.3f}]"


def _rank(groups: list[Group]) -> list[tuple[Group, Any]]:
    """Groups with their final estimate, best first (groups without evaluations last)."""
    scored = [(g, final_estimate(g)) for g in groups]
    return sorted(scored, key=lambda ge: -float(ge[1].point) if ge[1] is not None else math.inf)


def run_status(run: Run) -> str:
    steps = int(run.config.get("steps") or 0)
    final = run.final
    if final is None:
        return "no evaluation yet"
    if final[0] >= steps:
        return "finished"
    return f"at {final[0]} of {steps} env steps"


# -------------------------------------------------------------------------------- sections
def _curve_section(env: str, ranked: list[tuple[Group, Any]], out: Path) -> list[h.Html]:
    shown = [g for g, est in ranked if est is not None][:MAX_PLOTTED]
    if not shown:
        return [h.tag("p", f"{env}: no evaluation yet.", class_="note")]
    curves = {g.label: [r.curve for r in g.runs] for g in shown}
    more = f" (the {len(shown)} best of {len(ranked)} settings)" if len(ranked) > len(shown) else ""
    band = (
        f"mean over seeds (IQM from {IQM_MIN_SEEDS} seeds) with a 95 % bootstrap band, up to "
        "the step every seed of a setting reached"
    )
    mean = plot_groups(curves, out / f"success_{env}.png", title=f"{env}{more}")
    goals = plot_per_goal(curves, out / f"success_per_goal_{env}.png", title=f"{env}: per goal")
    return [
        h.figure(mean.name, f"{env}: mean success over the evaluation goals{more}; {band}."),
        h.figure(goals.name, f"{env}: success per evaluation goal against env steps; {band}."),
    ]


def _final_table(env: str, ranked: list[tuple[Group, Any]]) -> h.Html:
    rows = []
    for group, est in ranked:
        steps = [r.final[0] for r in group.runs if r.final is not None]
        span = (
            "-" if not steps else f"{min(steps)}" + (f"-{max(steps)}" * (max(steps) != min(steps)))
        )
        stat = est.statistic if est is not None else "-"
        rows.append(
            [
                group.label,
                len(group.runs),
                span,
                stat,
                _ci(est),
                published(env, group.method) or "-",
            ]
        )
    headers = ["setting", "seeds", "env steps", "statistic", "final success [95 % CI]", "published"]
    return h.table(headers, rows)


def _sweep_table(sweep: Path, rows: list[dict[str, Any]], runs: dict[Path, Run]) -> h.Html:
    """A sweep's trials, best final success first: swept fields, seed, the host of the latest
    start and how many starts (retries after a lost node and resumes count), status."""
    keys = list(dict.fromkeys(k for row in rows for k in row.get("cell", {})))
    table_rows, classes = [], []
    entries = []
    for row in rows:
        run = runs.get((sweep / row["logdir"]).resolve())
        final = run.final if run is not None else None
        status = row.get("status", "?")
        if run is not None and run_status(run) == "finished":
            status = "finished" if status != "skipped" else status
        elif status in ("pending", "finished", "skipped") and run is not None:
            status = run_status(run)
        entries.append((row, run, final, status))
    entries.sort(key=lambda e: (e[2] is None, -(e[2][1] if e[2] else 0.0)))
    for rank, (row, run, final, status) in enumerate(entries, 1):
        name = h.link(f"#{run.slug}", row["name"]) if run is not None else h.text(row["name"])
        error = row.get("error") or ""
        table_rows.append(
            [
                rank,
                name,
                *(h.text(row.get("cell", {}).get(k, "")) for k in keys),
                row.get("seed", ""),
                row.get("hostname") or "-",
                len(row.get("attempts") or []) or "-",
                f"{status}: {error}" if error else status,
                final[0] if final else "-",
                _fmt(final[1]) if final else "-",
            ]
        )
        classes.append("failed" if row.get("status") == "failed" else "")
    headers = ["rank", "trial", *keys, "seed", "host", "starts", "status", "env steps"]
    headers.append("final success")
    return h.table(headers, table_rows, classes)


def _copy(src: Path, dst: Path) -> Path:
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dst)
    return dst


def _maybe_has_goal_map(run: Run) -> bool:
    return run.env in GOAL_MAP_ENVS or run.env.startswith("gym:")


def _run_section(run: Run, out: Path, draw_figures: bool) -> list[h.Html]:
    from peg.report.goal_map import plot_goal_maps

    note = None
    figures_dir = run.path / "figures"
    if draw_figures and not (figures_dir / "final_states.png").exists():
        from peg.report.figures import make_figures

        try:
            make_figures(run.path)
        except (PegError, NotImplementedError) as e:
            note = f"figures not drawn: {e}"
    here = out / "runs" / run.slug
    if here.exists():
        shutil.rmtree(here)
    items: list[h.Html] = []
    for name, caption in RUN_FIGURES:
        if (figures_dir / name).exists():
            dst = _copy(figures_dir / name, here / name)
            items.append(h.figure(dst.relative_to(out).as_posix(), caption))
    for gif in sorted(figures_dir.glob("eval_goal_*.gif")):
        dst = _copy(gif, here / gif.name)
        goal = gif.stem.removeprefix("eval_goal_")
        items.append(h.figure(dst.relative_to(out).as_posix(), f"evaluation episode, goal {goal}"))
    dst = None
    if _maybe_has_goal_map(run) and any((run.path / "replay").glob("ep-*.npz")):
        # A gym env with 1-d goals has no x-y map; one whose package is missing here neither.
        with contextlib.suppress(PegError):
            dst = plot_goal_maps(
                {run.slug: run.path}, here / "goal_map.png", max_episodes=GOAL_MAP_EPISODES
            )
    if dst is not None:
        items.append(
            h.figure(
                dst.relative_to(out).as_posix(),
                "goal-picker map (paper Figure 9): goals chosen (crosses) and where the achiever "
                "handed over to the explorer (dots) in the training episodes (at most "
                f"{GOAL_MAP_EPISODES}, evenly spaced), in four windows of training time",
            )
        )
    final = run.final
    facts = [
        f"env {run.env}, method {run.method}, seed {run.config.get('seed')}",
        run_status(run),
        f"last evaluation: {_fmt(final[1])} at {final[0]} env steps" if final else "",
        str(run.path),
    ]
    parts = [
        h.tag("h3", run.slug, id=run.slug),
        h.tag("p", " · ".join(f for f in facts if f), class_="note"),
    ]
    if note:
        parts.append(h.tag("p", note, class_="note"))
    if not items:
        parts.append(
            h.tag(
                "p",
                "no figures yet (peg figures --logdir DIR, or peg report --figures)",
                class_="note",
            )
        )
    parts.extend(items)
    parts.append(h.details("config.yaml", h.tag("pre", run.config_text)))
    return parts


# ------------------------------------------------------------------------------------ main
def make_report(paths: list[Path], out: Path, draw_figures: bool = False) -> Path:
    """Write `out/report.html` and its figures for the runs at or under `paths`."""
    paths = [Path(p) for p in paths]
    out = Path(out)
    runs = find_runs(paths)
    groups = group_runs(runs)
    out.mkdir(parents=True, exist_ok=True)
    body: list[h.Html] = [
        h.tag("h1", "peg report"),
        h.tag(
            "p",
            f"{len(runs)} runs in {len(groups)} settings from "
            f"{', '.join(str(p) for p in paths)}; written {time.strftime('%Y-%m-%d %H:%M')}. "
            "Success is the fraction of the environment's evaluation goals reached by the "
            "deterministic achiever.",
            class_="note",
        ),
    ]
    for env in dict.fromkeys(g.env for g in groups):
        ranked = _rank([g for g in groups if g.env == env])
        body.append(h.tag("h2", f"{env}: success"))
        body.extend(_curve_section(env, ranked, out))
        body.append(h.tag("h3", f"{env}: final success per setting, best first"))
        body.append(_final_table(env, ranked))
        body.append(h.tag("p", f"published: {SOURCE}", class_="note"))
    by_path = {r.path.resolve(): r for r in runs}
    for sweep in dict.fromkeys(r.sweep for r in runs if r.sweep is not None):
        rows = read_sweep(sweep) or []
        body.append(h.tag("h2", f"sweep {sweep}: trials, best first"))
        body.append(_sweep_table(sweep, rows, by_path))
    body.append(h.tag("h2", "runs"))
    for run in runs:
        body.extend(_run_section(run, out, draw_figures))
    path = out / "report.html"
    tmp = path.with_name("report.html.tmp")
    tmp.write_text(h.page("peg report", body))
    os.replace(tmp, path)
    return path

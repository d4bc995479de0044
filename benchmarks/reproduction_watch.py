"""Append reproduction rows while long runs train: one evaluation per milestone of env steps.

    python benchmarks/reproduction_watch.py RUN [RUN ...] [--every 50000] [--episodes 5]
        [--csv docs/results/reproduction.csv] [--results docs/results --readme README.md]

Every --poll seconds, for each run: when its latest checkpoint has reached a multiple M of
--every env steps and the table has no `peg` row of that run (env, method, seed) in
[M, M + every), that checkpoint is copied with the run's config.yaml to --keep/RUN_NAME-M/ (a
run directory of its own, which the probes can read after the run has moved on), evaluated
there with --episodes per goal and its row appended (the row states the checkpoint's own env
steps, at most one checkpoint interval past M); the achiever's reach is measured there too
(`eval_distances.py --rings` into RUN_NAME-M/rings.jsonl, about 10 CPU seconds). After an
append the results index (docs/results/README.md and the README's table) is regenerated;
pointmaze.md's campaign table and the figure are redrawn by `scripts/campaign.sh save`. Exits
once no trainer writes any of the runs and every milestone reached has its row. Writes only
the table, the index and --keep.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import time
from pathlib import Path

from peg.report.index import write_index
from peg.report.reproduction import append_row, measure_row, read_rows, run_identity
from peg.run.checkpoint import Checkpointer, checkpoint_env_steps
from peg.run.rundir import lock_holder, write_text_atomic


def keep_checkpoint(run: Path, into: Path) -> Path | None:
    """`into` made a run directory holding a copy of the run's newest checkpoint and its
    config.yaml (an earlier, unfinished copy is replaced); None if there is no checkpoint."""
    newest = Checkpointer(run / "checkpoints").paths()
    if not newest:
        return None
    if into.exists():
        shutil.rmtree(into)
    (into / "checkpoints").mkdir(parents=True)
    shutil.copyfile(run / "config.yaml", into / "config.yaml")
    try:  # the trainer removes a checkpoint two saves later; copied first, then renamed
        shutil.copyfile(newest[-1], into / "checkpoints" / f"{newest[-1].name}.tmp")
    except FileNotFoundError:
        return None
    (into / "checkpoints" / f"{newest[-1].name}.tmp").rename(into / "checkpoints" / newest[-1].name)
    return into


def has_row(rows: list[dict[str, str]], like: dict[str, str], low: int, high: int) -> bool:
    """Whether a `peg` row of the same env, method and seed lies in [low, high)."""
    return any(
        r["source"] == "peg"
        and all(r[k] == like[k] for k in ("env", "method", "seed"))
        and low <= int(r["env_steps"]) < high
        for r in rows
    )


def watch_once(run: Path, ns: argparse.Namespace) -> bool:
    """Evaluate the run's latest checkpoint if it opens a milestone without a row; True if so."""
    steps = checkpoint_env_steps(run)
    if steps is None or steps < ns.every:
        return False
    rows = read_rows(ns.csv) if ns.csv.exists() else []
    identity = run_identity(run)
    milestone = steps // ns.every * ns.every
    if has_row(rows, identity, milestone, milestone + ns.every):
        return False
    copying = keep_checkpoint(run, ns.keep / f"{run.name}-copying")
    if copying is None:
        return False
    steps = checkpoint_env_steps(copying)  # the copy: the trainer may have saved a newer one since
    milestone = steps // ns.every * ns.every
    kept = ns.keep / f"{run.name}-{milestone}"
    if kept.exists():
        shutil.rmtree(kept)
    copying.rename(kept)
    row = measure_row(kept, ns.episodes, ns.seed)
    rings = kept / "rings.jsonl"
    probe = [sys.executable, str(Path(__file__).parent / "eval_distances.py"), str(kept)]
    done = subprocess.run([*probe, "--rings"], capture_output=True, text=True)
    if done.returncode == 0:  # written whole or not at all: `campaign.sh save` copies it
        write_text_atomic(rings, done.stdout, "the milestone's row is appended all the same")
    else:
        print(f"{kept}: the reach probe failed: {done.stderr.strip()[-500:]}", flush=True)
    append_row(ns.csv, row)
    write_index(ns.results, ns.readme)
    print(f"{run}: {row['env_steps']} env steps, success {row['success_mean']}", flush=True)
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--every", type=int, default=50_000, help="milestone, env steps")
    parser.add_argument("--episodes", type=int, default=5, help="episodes per goal")
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed")
    parser.add_argument("--csv", type=Path, default=Path("docs/results/reproduction.csv"))
    parser.add_argument("--results", type=Path, default=Path("docs/results"))
    parser.add_argument("--readme", type=Path, default=Path("README.md"))
    parser.add_argument("--poll", type=float, default=300.0, help="seconds between looks")
    parser.add_argument(
        "--keep",
        type=Path,
        default=Path("runs/milestones"),
        help="where each evaluated milestone checkpoint is kept",
    )
    ns = parser.parse_args()
    while True:
        alive = [run for run in ns.runs if lock_holder(run) is not None]
        for run in ns.runs:
            while watch_once(run, ns):
                pass
        if not alive:
            return
        time.sleep(ns.poll)


if __name__ == "__main__":
    main()

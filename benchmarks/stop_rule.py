"""Issue 24's stop rule for the reproduction campaign, from the data committed under DIR.

    python benchmarks/stop_rule.py docs/results/raw/issue24-campaign [--at 100000 200000]

DIR is what `scripts/campaign.sh save` keeps: coverage.json (cells visited by each run and by
random actions at the --at steps) and per run NAME/rings_STEPS.jsonl (the achiever's reach, by
`eval_distances.py --rings` on the milestone checkpoint: the farthest ring of which every
distance is reached in half the episodes, and the success over every cell). The rule, at the
second step: stop when the run's coverage is not clearly ahead of random actions (fewer than
MARGIN more cells) and neither reach measure has grown since the first step. Prints a
Markdown table, one row per run.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from preset_study_table import reach_measures

MARGIN = 0.05
"""'Clearly ahead' of random actions: at least this fraction of the maze's cells more (5 of the
shipped maze's 100; compared in whole cells of it, as coverage.json's fractions are)."""
CELLS = 100


def verdict(
    coverage: float, random: float, reach_then: tuple[int, float], reach_now: tuple[int, float]
) -> str:
    """The stop rule in words (coverage as fractions of the maze's cells; reach as (farthest
    ring reached, success over every cell)). Both reach measures take 1 episode per cell and
    are noisy, so the reach counts as grown when either grew."""
    ahead = round((coverage - random) * CELLS) >= round(MARGIN * CELLS)
    grown = reach_now[0] > reach_then[0] or reach_now[1] > reach_then[1]
    if ahead or grown:
        why = " and ".join(
            [*(["coverage clearly ahead of random"] * ahead), *(["reach grown"] * grown)]
        )
        return f"go on ({why})"
    return "stop and diagnose (coverage not clearly ahead of random, reach not grown)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dir", type=Path)
    parser.add_argument("--at", type=int, nargs=2, default=[100_000, 200_000])
    ns = parser.parse_args()
    first, second = ns.at
    rows = json.loads((ns.dir / "coverage.json").read_text())
    chance = next(r for r in rows if r["run"] == "random actions")["coverage_at"]
    print(
        f"| run | % of maze cells visited at {first:,} / {second:,} | random actions | "
        f"reach (success over every cell) at {first:,} / {second:,} | stop rule at {second:,} |"
    )
    print("|---|---|---|---|---|")
    for row in rows:
        if row["run"] == "random actions":
            continue
        name = f"pointmaze-{row['run']}"
        cells = [row["coverage_at"].get(str(s)) for s in (first, second)]
        rand = [chance.get(str(s)) for s in (first, second)]
        rings = [ns.dir / name / f"rings_{s}.jsonl" for s in (first, second)]
        reached = [reach_measures(p) if p.exists() else None for p in rings]
        if None in (*cells, *rand):
            rule = f"not at {second:,} env steps yet"
        elif None in reached:
            rule = "no reach measured at " + " and ".join(
                f"{s:,}" for s, r in zip(ns.at, reached, strict=True) if r is None
            )
        else:
            rule = verdict(cells[1], rand[1], reached[0], reached[1])

        def pair(values: list) -> str:
            return " / ".join("-" if v is None else f"{round(v * 100)}" for v in values)

        reaches = " / ".join("-" if r is None else f"{r[0]} ({r[1]:.2f})" for r in reached)
        print(f"| {row['run']} | {pair(cells)} | {pair(rand)} | {reaches} | {rule} |")


if __name__ == "__main__":
    main()

"""The reproduction campaign's table on docs/results/pointmaze.md, from the committed data.

    python benchmarks/campaign_table.py docs/results/raw/issue24-campaign \
        --page docs/results/pointmaze.md [--csv docs/results/reproduction.csv]

One row per 5e4 env steps that a campaign run has reached: each run's success (its
reproduction.csv row, 5 episodes per goal, at the checkpoint's env steps), the paper's PEG at
those steps, the maze cells visited by each run and by random actions (DIR/coverage.json) and
each run's reach (DIR/NAME/rings_STEPS.jsonl). The table replaces the page's generated block;
`scripts/campaign.sh save` runs it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from preset_study_table import reach_measures

from peg.report.index import replace_block
from peg.report.reproduction import paper_at, read_rows, run_identity

COMMAND = "benchmarks/campaign_table.py"
EVERY = 50_000


def table(folder: Path, csv_rows: list[dict[str, str]]) -> str:
    """The Markdown table of the campaign runs kept in `folder`."""
    runs = sorted(  # PEG first
        (p for p in folder.iterdir() if (p / "config.yaml").is_file()),
        key=lambda p: ("-peg-" not in p.name, p.name),
    )
    coverage = {
        r["run"]: r["coverage_at"] for r in json.loads((folder / "coverage.json").read_text())
    }
    names = [run.name.removeprefix("pointmaze-") for run in runs]
    head = ["env steps", *(f"{n}: success" for n in names), "paper's PEG"]
    head += [
        f"cells visited: {' / '.join([*names, 'random'])}",
        f"reach (success over every cell): {' / '.join(names)}",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    ours = {}
    for run in runs:
        like = run_identity(run)
        ours[run.name] = [
            r
            for r in csv_rows
            if r["source"] == "peg" and all(r[k] == like[k] for k in ("env", "method", "seed"))
        ]
    milestones = sorted({int(r["env_steps"]) // EVERY * EVERY for rs in ours.values() for r in rs})
    for m in milestones:
        cells = []
        for run in runs:
            at = [r for r in ours[run.name] if m <= int(r["env_steps"]) < m + EVERY]
            cells.append(
                f"{float(at[0]['success_mean']):.2f} ({int(at[0]['env_steps']):,})" if at else "-"
            )
        paper = paper_at(csv_rows, "pointmaze", "peg", m)
        cells.append("-" if paper is None else f"{paper:.2f}")
        visited = [coverage.get(key, {}).get(str(m)) for key in [*names, "random actions"]]
        cells.append(" / ".join("-" if v is None else f"{round(v * 100)}" for v in visited))
        reached = []
        for run in runs:
            rings = run / f"rings_{m}.jsonl"
            if rings.exists():
                farthest, every_cell = reach_measures(rings)
                reached.append(f"{farthest} ({every_cell:.2f})")
            else:
                reached.append("-")
        cells.append(" / ".join(reached))
        lines.append(f"| {m:,} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dir", type=Path)
    parser.add_argument("--page", type=Path, required=True)
    parser.add_argument("--csv", type=Path, default=Path("docs/results/reproduction.csv"))
    ns = parser.parse_args()
    text = replace_block(ns.page, table(ns.dir, read_rows(ns.csv)), COMMAND)
    ns.page.write_text(text)


if __name__ == "__main__":
    main()

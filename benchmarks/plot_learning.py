"""Plot success curves of run directories: python benchmarks/plot_learning.py OUT.png LABEL=DIR...

Used for the figures in docs/results/. `--goal goal_0` adds that goal's curve (goal 0 = (9, 9)).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from peg.report.curves import plot_success


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("out", type=Path)
    parser.add_argument("runs", nargs="+", help="LABEL=RUN_DIR")
    parser.add_argument("--goal", default=None)
    ns = parser.parse_args()
    runs = dict(r.split("=", 1) for r in ns.runs)
    print(plot_success({k: Path(v) for k, v in runs.items()}, ns.out, ns.goal))


if __name__ == "__main__":
    main()

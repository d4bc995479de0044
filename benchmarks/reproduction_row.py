"""Evaluate a run directory's latest checkpoint and append its row to a reproduction table.

Run: .venv/bin/python benchmarks/reproduction_row.py RUN --episodes 5 [--csv CSV]
(CSV default: docs/results/reproduction.csv).
The row (env, method, seed, env steps, mean success, episodes per goal, source `peg`, commit,
machine) is printed as JSON and appended; docs/results/README.md says what reads it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from peg.errors import PegError
from peg.report.reproduction import append_row, measure_row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="run directory")
    parser.add_argument("--episodes", type=int, default=5, help="episodes per goal")
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed")
    parser.add_argument("--csv", type=Path, default=Path("docs/results/reproduction.csv"))
    ns = parser.parse_args()
    try:
        if ns.episodes <= 0:
            raise PegError(f"--episodes must be a positive integer, got {ns.episodes}")
        row = measure_row(ns.run, ns.episodes, ns.seed)
        append_row(ns.csv, row)
    except PegError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(row))
    return 0


if __name__ == "__main__":
    sys.exit(main())

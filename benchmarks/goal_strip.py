"""Draw an environment's evaluation goals:

python benchmarks/goal_strip.py ENV OUT.png [--columns N]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from peg.envs.registry import make_env
from peg.report.figures import goal_strip_figure


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("env")
    parser.add_argument("out", type=Path)
    parser.add_argument("--columns", type=int, default=8)
    ns = parser.parse_args()
    print(goal_strip_figure(make_env(ns.env), ns.out, ns.columns))


if __name__ == "__main__":
    main()

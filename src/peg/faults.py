"""Test-only fault points: places where the fault-injection tests (tests/faults) can kill a run.

With ``PEG_FAULT_PAUSE=NAME:SECONDS[,NAME:SECONDS...]`` in the environment, each time the code
reaches the fault point NAME it prints ``peg-fault: NAME`` on stderr and sleeps SECONDS, so a
test can send a signal while the process is inside that phase. Without the variable (every real
run) a fault point is one environment lookup and does nothing.

Points: ``start`` (a trainer is being set up, before its signal handlers), ``collect`` (a
batch of episodes is about to be collected), ``update`` (an update is
about to run), ``episode-write`` (an episode's temp file is written and synced, not yet renamed),
``checkpoint-write`` (a checkpoint's temp file is written and synced, not yet renamed).
"""

from __future__ import annotations

import os
import sys
import time

ENV_VAR = "PEG_FAULT_PAUSE"


def point(name: str) -> None:
    """A fault point (see the module docstring)."""
    spec = os.environ.get(ENV_VAR)
    if not spec:
        return
    for item in spec.split(","):
        point_name, _, seconds = item.partition(":")
        if point_name.strip() == name:
            print(f"peg-fault: {name}", file=sys.stderr, flush=True)
            time.sleep(float(seconds or 0))

"""Where one update's CPU time goes: its parts and its most expensive operators.

    OMP_NUM_THREADS=1 python benchmarks/profile_update.py [--preset cpu] [--rows 15]

Builds the agent and a synthetic batch as `peg bench update` does, warms up, then profiles one
`Agent.train_step` with `torch.profiler`. The world model's loss, the achiever's step, the
ensemble's update and the explorer's step are timed as labelled regions (wrapped, not
re-implemented); "rest" is the remainder (the world model's backward pass and optimiser step).
Prints one JSON line of seconds per part, then the operator table sorted by self CPU time.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from typing import Any

import torch
from torch.profiler import ProfilerActivity, profile, record_function

from peg.agent import Agent, obs_spec
from peg.bench import synthetic_batch
from peg.config import base_config
from peg.device import pick_device, resolve_precision
from peg.envs.registry import make_env


def labelled(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    def run(*args: Any, **kwargs: Any) -> Any:
        with record_function(name):
            return fn(*args, **kwargs)

    return run


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--env", default="pointmaze")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--rows", type=int, default=15)
    ns = parser.parse_args()
    cfg = base_config(ns.env, (ns.preset,))
    device = pick_device(cfg.device)
    env = make_env(cfg.env)
    torch.manual_seed(0)
    agent = Agent(obs_spec(env), cfg, device, resolve_precision(cfg.precision, device))
    batch = synthetic_batch(cfg, env, device)
    parts = {
        "world model loss (forward)": (agent.wm, "loss"),
        "achiever step": (agent.achiever, "train_step"),
        "ensemble update": (agent.explorer.disagreement, "update"),
        "explorer step": (agent.explorer, "train_step"),
    }
    for name, (owner, attr) in parts.items():
        setattr(owner, attr, labelled(name, getattr(owner, attr)))
    for _ in range(2):
        agent.train_step(batch)
    with profile(activities=[ProfilerActivity.CPU]) as prof, record_function("update"):
        agent.train_step(batch)
    totals = {e.key: e.cpu_time_total / 1e6 for e in prof.key_averages() if e.key in parts}
    update = next(e.cpu_time_total for e in prof.key_averages() if e.key == "update") / 1e6
    seconds = {name: round(totals.get(name, 0.0), 3) for name in parts}
    seconds["rest"] = round(update - sum(totals.values()), 3)
    print(
        json.dumps(
            {
                "preset": ns.preset,
                "threads": torch.get_num_threads(),
                "update_s": round(update, 3),
                **seconds,
            }
        )
    )
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=ns.rows))


if __name__ == "__main__":
    main()

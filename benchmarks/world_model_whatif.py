"""Would more world-model training stop imagination going through walls? A what-if on a kept
checkpoint of a Point Maze run.

    python benchmarks/world_model_whatif.py CKPT_DIR --replay RUN_DIR [--arms 16x1 45x2]
        [--updates 1000] [--report-every 250] [--free-nats F] [--fresh {run,paper}] [--seed 0]

The checkpoint's achiever acts once: one deterministic episode to every cell of the maze
(`open_loop_reach.real_episodes`). Each `--arms` entry BxK trains a copy of the run's world
model (and its optimizer's state) with `Agent.world_model_step`, K steps of B uniform 50-step
sequences of the run's replay up to the checkpoint per update: `16x1` is the `cpu` preset's
update, `45x2` the original's (a uniform and a recent batch of 45; its recent batch is a second
uniform one on Point Maze). `--free-nats` trains the copies with that KL floor instead of the
run's (below it the batch's mean KL gives the prior no gradient). `--fresh` starts each copy
from fresh weights instead, of the run's sizes or of the original's (deterministic 200,
stochastic 50, hidden 200, MLPs of 400 units), to compare model sizes at equal updates. Every
arm draws the same sequences in the same order. Before the first update and every
`--report-every` updates, one JSON line: how the copy predicts those fixed episodes open loop
from their first observation (`open_loop_reach.band_lines`): the share of predicted paths that
go through a wall within the achiever's imagination horizon and over the episode, the position
error at that horizon per band of maze distance, the predicted and real success, the posterior's
error; and the world-model losses since the last line and the CPU seconds per update. Reads the
directories only.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import re
import time
from pathlib import Path

import numpy as np
import torch
from fitness_map import parse_whatif, whatif_parser
from open_loop_reach import band_lines, pooled, real_episodes

from peg.agent import Agent
from peg.config import ModelConfig
from peg.replay import Replay
from peg.report.reproduction import git_commit
from peg.run.trainer import to_batch


def arm(text: str) -> tuple[int, int]:
    """(sequences per batch, batches per update) from 'BxK'; argparse's error otherwise."""
    if not (match := re.fullmatch(r"(\d+)x(\d+)", text)) or 0 in (int(match[1]), int(match[2])):
        raise argparse.ArgumentTypeError(f"{text!r}: give BATCHxSTEPS, e.g. 16x1 or 45x2")
    return int(match[1]), int(match[2])


SIZES = ("deter", "stoch", "hidden", "units")
"""The world model's sizes that the original's and the `cpu` preset's differ in."""


def fresh_agent(run_agent: Agent, sizes: str) -> Agent:
    """A freshly initialised agent beside `run_agent` (torch's seed as set): its world model of
    the run's sizes ("run") or of the original's ("paper", `ModelConfig`'s defaults)."""
    cfg = run_agent.cfg
    model = cfg.model if sizes == "run" else ModelConfig()
    cfg = dataclasses.replace(cfg, model=model)
    return Agent(run_agent.spec, cfg, run_agent.device, run_agent.precision)


def main() -> None:
    parser = whatif_parser(updates=1000, report_every=250)
    parser.add_argument("--arms", type=arm, nargs="+", default=[(16, 1), (45, 2)])
    parser.add_argument(
        "--free-nats", type=float, help="the copies' KL free nats (default: the run's)"
    )
    parser.add_argument(
        "--fresh",
        choices=("run", "paper"),
        help="start each copy from fresh weights: of the run's sizes or of the original's",
    )
    ns, probe = parse_whatif(parser)
    run_agent, cfg = probe.agent, probe.cfg
    maze, cells, episodes = real_episodes(cfg, run_agent)
    replay = Replay(cfg.replay_capacity)
    for episode in probe.episodes:
        replay.add(episode)
    key, horizon = run_agent.wm.spec.kind, cfg.behavior.horizon
    commit = git_commit(Path(__file__).parent, ("src", "benchmarks"))

    def report(agent, name: str, updates: int, losses: dict[str, list[float]], cpu_s: float):
        torch.manual_seed(ns.seed)  # the same posterior samples at every report
        lines = band_lines(agent, maze, cells, episodes, horizon)
        bands = {x["cells_from_start"]: x for x in lines}
        line = {
            "ckpt_dir": str(ns.ckpt_dir),
            "env_steps": probe.steps,
            "arm": name,
            "updates": updates,
            "imagination_horizon": horizon,
            "paths_through_walls_within_horizon": round(
                pooled(lines, "predicted_paths_through_walls_within_it"), 3
            ),
            "paths_through_walls": round(pooled(lines, "predicted_paths_through_walls"), 3),
            "through_walls_within_horizon_by_band": {
                b: x["predicted_paths_through_walls_within_it"] for b, x in bands.items()
            },
            "error_at_horizon_by_band": {
                b: x["position_error_by_horizon"].get(str(horizon)) for b, x in bands.items()
            },
            "predicted_success_by_band": {b: x["predicted_success"] for b, x in bands.items()},
            "real_success_by_band": {b: x["real_success"] for b, x in bands.items()},
            "posterior_position_error": round(pooled(lines, "posterior_position_error"), 3),
            "free_nats": agent.wm.cfg.free_nats,
            "world_model": "checkpoint" if ns.fresh is None else f"fresh, {ns.fresh} sizes",
            "model_sizes": {k: getattr(agent.wm.cfg, k) for k in SIZES},
            **{k: round(float(np.mean(v)), 4) if v else None for k, v in losses.items()},
            "cpu_s_per_update": round(cpu_s, 3) if updates else None,
            "commit": commit,
        }
        print(json.dumps(line), flush=True)

    for batch, steps in ns.arms:
        rng = np.random.default_rng(ns.seed)  # every arm draws the same sequences
        torch.manual_seed(ns.seed)
        agent = copy.deepcopy(run_agent) if ns.fresh is None else fresh_agent(run_agent, ns.fresh)
        if ns.free_nats is not None:
            agent.wm.cfg = dataclasses.replace(agent.wm.cfg, free_nats=ns.free_nats)
        name = f"{batch}x{steps}"
        losses: dict[str, list[float]] = {"wm/loss": [], "wm/recon": [], "wm/kl": []}
        report(agent, name, 0, losses, 0.0)
        clock = time.process_time()
        for update in range(1, ns.updates + 1):
            for _ in range(steps):
                sample = replay.sample(batch, cfg.seq_len, rng=rng)
                _, metrics = agent.world_model_step(to_batch(sample, key, agent.device))
                for k, v in losses.items():
                    v.append(float(metrics[k]))
            if update % ns.report_every == 0 or update == ns.updates:
                cpu_s = (time.process_time() - clock) * steps / len(losses["wm/loss"])
                report(agent, name, update, losses, cpu_s)
                losses = {k: [] for k in losses}
                clock = time.process_time()


if __name__ == "__main__":
    main()

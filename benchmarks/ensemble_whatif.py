"""Would another disagreement ensemble mark the imagined never-visited cells? A what-if on a
kept checkpoint of a Point Maze run.

    python benchmarks/ensemble_whatif.py CKPT_DIR --replay RUN_DIR
        [--ensembles own 5x3x128 10x4x400] [--updates 2000] [--report-every 500] [--pool 4096]
        [--samples 16] [--seed 0]

The checkpoint's world model and achiever stay frozen. Each `--ensembles` entry, a fresh
ensemble of that size (heads x layers x units) or `own` (a copy of the run's ensemble and its
optimizer from the checkpoint), learns as the run's did (`Disagreement.update`, its learning
rate and batch of 16 x 50) from the posterior of `--pool` real 50-step sequences of the run's
replay up to the checkpoint, for `--updates` steps, each from the same batches. Before its
first step and every `--report-every` steps, one JSON line: the mean reward over the achiever's
imagined states (`--samples` rollouts to every cell, as `fitness_map.py`) whose decoded cell
the run visited and over those it never did, with their ratio; the rank correlation of the
reward with the visits of the cell on 64 real sequences of the same replay (not held out: most
of their episodes are also in the pool) and the ratio of its least- to most-visited quarter;
and the mean training loss since the last line. An ensemble that marks novelty gives the
imagined never-visited states more reward (ratio above 1) and rare real states more than
frequent ones. Reads the directories only.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import torch
from fitness_map import (
    REWARD_SEQUENCES,
    imagine,
    imagined_in_unvisited,
    imagined_rewards,
    parse_whatif,
    real_rewards,
    real_sequences,
    split_mean,
    whatif_parser,
)

from peg.behavior.explorer import Disagreement
from peg.report.reproduction import git_commit

OWN = "own"
"""The `--ensembles` entry for the run's own ensemble, trained on from its checkpoint."""


def ensemble_size(text: str) -> tuple[int, int, int] | str:
    """(heads, layers, units) from 'KxLxU', or `OWN`; argparse's error for anything else."""
    if text == OWN:
        return OWN
    if not (match := re.fullmatch(r"(\d+)x(\d+)x(\d+)", text)) or 0 in map(int, match.groups()):
        raise argparse.ArgumentTypeError(
            f"{text!r}: give {OWN} or HEADSxLAYERSxUNITS, e.g. 10x4x400"
        )
    heads, layers, units = map(int, match.groups())
    return heads, layers, units


def main() -> None:
    parser = whatif_parser(updates=2000, report_every=500)
    parser.add_argument(
        "--ensembles", type=ensemble_size, nargs="+", default=[OWN, (5, 3, 128), (10, 4, 400)]
    )
    parser.add_argument(
        "--pool", type=int, default=4096, help="real 50-step sequences the ensembles learn from"
    )
    parser.add_argument("--samples", type=int, default=16, help="rollouts per cell")
    ns, probe = parse_whatif(parser, "--samples")
    agent, cfg = probe.agent, probe.cfg
    if ns.pool < cfg.batch:
        parser.error(f"--pool {ns.pool}: need at least the run's batch, {cfg.batch} sequences")
    rollouts = imagine(probe, ns.samples)
    new = imagined_in_unvisited(probe, rollouts)
    held_out, held_out_sample = real_sequences(
        probe.episodes, cfg, agent, ns.seed + 1, REWARD_SEQUENCES
    )
    pool, pool_sample = real_sequences(probe.episodes, cfg, agent, ns.seed + 2, ns.pool)
    pool = pool.map(lambda x: x.transpose(0, 1))  # (B, T), as the replay's batches
    pool_action = torch.as_tensor(pool_sample["action"], device=agent.device)
    commit = git_commit(Path(__file__).parent, ("src", "benchmarks"))

    def report(ensemble: Disagreement, name: str, updates: int, loss: float | None) -> None:
        with agent.autocast():
            imagined = split_mean(imagined_rewards(ensemble, rollouts), new, 5)
        seen, unseen = imagined["visited_cells"], imagined["unvisited_cells"]
        with agent.autocast():
            real = real_rewards(ensemble, held_out, held_out_sample, probe.maze, probe.visits)
        quarters = real["by_visits_quarter"]
        line = {
            "ckpt_dir": str(ns.ckpt_dir),
            "env_steps": probe.steps,
            "ensemble": name,
            "updates": updates,
            "train_loss": loss,
            "imagined_reward": imagined,
            "imagined_unvisited_over_visited": None if unseen is None else round(unseen / seen, 3),
            "imagined_states_in_unvisited_cells": int(new.sum()),
            "real_spearman_with_cell_visits": real["spearman_with_cell_visits"],
            "real_least_over_most_visited_quarter": round(
                quarters[0]["reward"] / quarters[-1]["reward"], 3
            ),
            "commit": commit,
        }
        print(json.dumps(line), flush=True)

    b = cfg.behavior
    for arm in ns.ensembles:
        rng = np.random.default_rng(ns.seed)  # every arm learns from the same batches
        torch.manual_seed(ns.seed)
        if arm == OWN:
            name = f"the run's ({b.ensemble}x{b.layers}x{b.units})"
            ensemble = copy.deepcopy(agent.explorer.disagreement)  # its optimizer's state too
        else:
            heads, layers, units = arm
            name = f"fresh {heads}x{layers}x{units}"
            size = dataclasses.replace(b, ensemble=heads, layers=layers, units=units)
            ensemble = Disagreement(
                agent.wm.feat_size, pool_action.shape[-1], cfg.model.stoch, size
            ).to(agent.device)
        report(ensemble, name, 0, None)
        losses = []
        for step in range(1, ns.updates + 1):
            pick = torch.as_tensor(rng.choice(ns.pool, cfg.batch, replace=False))
            with agent.autocast():
                out = ensemble.update(pool.map(lambda x, i=pick: x[i]), pool_action[pick])
            losses.append(float(out["ensemble/loss"]))
            if step % ns.report_every == 0 or step == ns.updates:
                report(ensemble, name, step, float(np.mean(losses)))
                losses = []


if __name__ == "__main__":
    main()

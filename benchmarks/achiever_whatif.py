"""Would more achiever training reach the far cells? A what-if on a kept checkpoint of a Point
Maze run.

    python benchmarks/achiever_whatif.py CKPT_DIR --replay RUN_DIR [--arms 16x200 45x0]
        [--updates 2000] [--report-every 500] [--pool 4096] [--td-negative-factor F] [--seed 0]

The checkpoint's world model stays frozen. Each `--arms` entry BxS trains a copy of the run's
achiever (actor, critic, temporal distance D and their optimizers) as the run does
(`Agent.achiever_inputs`, `Achiever.train_step`) on batches of B real 50-step sequences with S
imagination starts each (0: every state of the batch, as the original): `16x200` is the `cpu`
preset's update, `45x0` one of the original's two batches. `--td-negative-factor` trains the
copies' D with that many negative pairs per positive instead of the run's (0: none, the
original's Point Maze value). The batches come from the posterior
of `--pool` real sequences of the run's replay up to the checkpoint, computed once; every arm
draws the same batches. Before its first step and every `--report-every` steps, one JSON line:
the reach measure of the copy (`eval_distances.ring_rows`: one deterministic achiever episode
to every cell; at 0 updates exactly the checkpoint's own), its same-cell success pooled into
bands of `eval_distances.BAND` cells of maze distance and over every cell; the same success in
the world model (`--imagined` sampled achiever rollouts of an episode's length from the start
state to every cell, a success when a decoded state lies in the goal's cell); the mean of D (env
steps from the start state to each cell's goal, `fitness_map.start_distances`) per band; the
mean actor and D losses since the last line, and the CPU seconds per update. Reads the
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
from eval_distances import band_label, band_means, by_band, enters_cell, ring_rows
from fitness_map import (
    decoded_positions,
    parse_whatif,
    real_sequences,
    start_distances,
    whatif_parser,
)

from peg.envs.pointmaze import bfs_distances
from peg.goals.fitness import achiever_rollout
from peg.report.reproduction import git_commit


def arm(text: str) -> tuple[int, int]:
    """(sequences per batch, imagination starts) from 'BxS'; argparse's error otherwise."""
    if not (match := re.fullmatch(r"(\d+)x(\d+)", text)) or int(match[1]) == 0:
        raise argparse.ArgumentTypeError(f"{text!r}: give BATCHxSTARTS, e.g. 16x200 or 45x0")
    return int(match[1]), int(match[2])


def main() -> None:
    parser = whatif_parser(updates=2000, report_every=500)
    parser.add_argument("--arms", type=arm, nargs="+", default=[(16, 200), (45, 0)])
    parser.add_argument("--pool", type=int, default=4096, help="real 50-step sequences")
    parser.add_argument(
        "--td-negative-factor", type=float, help="D's negatives (default: the run's)"
    )
    parser.add_argument("--imagined", type=int, default=4, help="imagined rollouts per cell")
    ns, probe = parse_whatif(parser, "--imagined")
    biggest = max(batch for batch, _ in ns.arms)
    if ns.pool < biggest:
        parser.error(f"--pool {ns.pool}: need at least the largest batch, {biggest} sequences")
    agent, cfg = probe.agent, probe.cfg
    pool, sample = real_sequences(probe.episodes, cfg, agent, ns.seed + 2, ns.pool)
    pool = pool.map(lambda x: x.transpose(0, 1))  # (B, T), as the replay's batches
    obs = torch.as_tensor(sample[agent.wm.spec.kind], device=agent.device)
    commit = git_commit(Path(__file__).parent, ("src", "benchmarks"))
    run_achiever = agent.achiever
    dist = bfs_distances(probe.maze, probe.maze.start_cell)
    cell_distances = dist[probe.cells[:, 0].astype(int), probe.cells[:, 1].astype(int)]

    def imagined_success() -> np.ndarray:
        """Per cell: the share of `--imagined` rollouts that enter the goal's cell."""
        hits = np.zeros(len(probe.cells))
        for _ in range(ns.imagined):
            states, _ = achiever_rollout(agent, probe.latent, probe.embed, probe.env.episode_length)
            hits += enters_cell(probe.maze, decoded_positions(agent, states), probe.cells)
        return hits / ns.imagined

    def report(name: str, updates: int, losses: dict[str, list[float]], cpu_s: float) -> None:
        rows = ring_rows(cfg, agent, probe.steps)
        hits = sum(float(r["success_same_cell_mean"]) * int(r["goals"]) for r in rows)
        line = {
            "ckpt_dir": str(ns.ckpt_dir),
            "env_steps": probe.steps,
            "arm": name,
            "updates": updates,
            "same_cell_success_every_cell": round(hits / sum(int(r["goals"]) for r in rows), 3),
            "success_by_band": {band_label(b): round(s, 3) for b, s in by_band(rows).items()},
            "imagined_success_by_band": {
                band_label(b): round(s, 3)
                for b, s in band_means(imagined_success(), cell_distances).items()
            },
            "temporal_distance_by_band": {
                band_label(b): round(s, 2)
                for b, s in band_means(start_distances(probe), cell_distances).items()
            },
            "td_negative_factor": agent.achiever.distance.cfg.td_negative_factor,
            **{k: round(float(np.mean(v)), 4) if v else None for k, v in losses.items()},
            "cpu_s_per_update": round(cpu_s, 3) if updates else None,
            "commit": commit,
        }
        print(json.dumps(line), flush=True)

    try:
        for batch, starts in ns.arms:
            name = f"{batch}x{starts or batch * pool.stoch.shape[1]}"
            rng = np.random.default_rng(ns.seed)  # every arm draws the same batches
            torch.manual_seed(ns.seed)
            agent.achiever = copy.deepcopy(run_achiever)  # its optimizers' state too
            if ns.td_negative_factor is not None:
                distance = agent.achiever.distance
                distance.cfg = dataclasses.replace(
                    distance.cfg, td_negative_factor=ns.td_negative_factor
                )
            losses: dict[str, list[float]] = {"actor_loss": [], "td_loss": []}
            report(name, 0, losses, 0.0)
            clock = time.process_time()
            for step in range(1, ns.updates + 1):
                pick = torch.as_tensor(rng.choice(ns.pool, batch, replace=False))
                start, goals, sequence = agent.achiever_inputs(
                    pool.map(lambda x, i=pick: x[i]), obs[pick], starts
                )
                with agent.autocast():
                    out = agent.achiever.train_step(agent.wm, start, goals, sequence)
                losses["actor_loss"].append(float(out["achiever/actor_loss"]))
                losses["td_loss"].append(float(out["td/loss"]))
                if step % ns.report_every == 0 or step == ns.updates:
                    cpu_s = (time.process_time() - clock) / len(losses["td_loss"])
                    report(name, step, losses, cpu_s)
                    losses = {k: [] for k in losses}
                    clock = time.process_time()
    finally:
        agent.achiever = run_achiever


if __name__ == "__main__":
    main()

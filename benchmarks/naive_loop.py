"""Whole-loop speed of the `cpu` preset against a naive float32 implementation of the same model.

    OMP_NUM_THREADS=1 python benchmarks/naive_loop.py --steps 500 [--json OUT]

Both variants train the same model with the same schedule (`cpu` preset, Point Maze): after the
random prefill and pretraining (untimed), the loop collects episodes and runs the updates they
are owed for `--steps` env steps; that part is timed (wall and process CPU seconds).

- **peg**: the project as shipped: bf16 autocast where the CPU has it, the ensemble as one batched
  matrix product per layer, `envs` environments stepped in lockstep with batched inference.
- **naive**: what a direct port does: float32, the ensemble heads evaluated one after another in a
  Python loop, the disagreement reward from all predictions at once, one environment (one
  policy call per env step).

With one thread (`OMP_NUM_THREADS=1`), CPU seconds per env step are less inflated than
wall-clock by what else runs on the machine (not immune: see docs/results/speed.md); wall-clock
is reported beside them.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import torch
from torch import nn

from peg.behavior.explorer import Disagreement
from peg.cli import parse_train_config
from peg.models.nets import EnsembleMLP
from peg.run.trainer import Trainer


def looped_ensemble_forward(self: EnsembleMLP, x: torch.Tensor) -> torch.Tensor:
    """EnsembleMLP.forward written head by head (the naive variant); same function."""
    outs = []
    last = len(self.weights) - 1
    for k in range(self.heads):
        h = x if x.dim() == 2 else x[k]
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ w[k] + b[k]
            if i < last:
                h = nn.functional.elu(h)
        outs.append(h)
    return torch.stack(outs, 0)


def plain_reward(self: Disagreement, feat: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """Disagreement.reward as a direct port computes it: every head's prediction for every
    state at once, then their std (the naive variant); same function."""
    x = torch.cat([feat, action], -1).reshape(-1, feat.shape[-1] + action.shape[-1])
    preds = self.heads(x).float()
    var = (preds - preds.mean(0)).pow(2).sum(0) / (preds.shape[0] - 1)
    return (var + 1e-8).sqrt().mean(-1).reshape(feat.shape[:-1])


def timed_loop(args: list[str], steps: int, logdir: Path) -> dict[str, float]:
    """Prefill + pretrain untimed, then `steps` env steps of collection and updates, timed."""
    cfg = parse_train_config([*args, "--logdir", str(logdir), "--no-progress"])
    trainer = Trainer(cfg)
    while trainer.env_steps < cfg.prefill:
        trainer.collect(random_actions=True)
    while trainer.updates < trainer.updates_due():
        trainer.update()
    start_steps = trainer.env_steps
    wall, cpu = time.perf_counter(), time.process_time()
    while trainer.env_steps < start_steps + steps:
        trainer.collect(random_actions=False)
        while trainer.updates < trainer.updates_due():
            trainer.update()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    done = trainer.env_steps - start_steps
    return {
        "env_steps": done,
        "updates": trainer.updates,
        "wall_s": wall,
        "cpu_s": cpu,
        "env_steps_per_wall_s": done / wall,
        "env_steps_per_cpu_s": done / cpu,
        "precision": trainer.precision,
        "envs": cfg.envs,
        "threads": torch.get_num_threads(),
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--json", type=Path, default=None)
    ns = parser.parse_args()
    base = ["--env", "pointmaze", "--preset", "cpu", "--seed", "0"]
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        results["peg"] = timed_loop(base, ns.steps, Path(tmp) / "peg")
        print(json.dumps({"variant": "peg", **results["peg"]}))
        originals = EnsembleMLP.forward, Disagreement.reward
        EnsembleMLP.forward, Disagreement.reward = looped_ensemble_forward, plain_reward
        try:
            naive = [*base, "--precision", "fp32", "--envs", "1"]
            results["naive"] = timed_loop(naive, ns.steps, Path(tmp) / "naive")
        finally:
            EnsembleMLP.forward, Disagreement.reward = originals
        print(json.dumps({"variant": "naive", **results["naive"]}))
    ratio = results["peg"]["env_steps_per_cpu_s"] / results["naive"]["env_steps_per_cpu_s"]
    results["speedup_cpu_time"] = ratio
    results["speedup_wall"] = (
        results["peg"]["env_steps_per_wall_s"] / results["naive"]["env_steps_per_wall_s"]
    )
    print(json.dumps({"speedup_cpu_time": ratio, "speedup_wall": results["speedup_wall"]}))
    if ns.json:
        ns.json.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()

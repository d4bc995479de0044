"""The disagreement reward of near-identical heads in each precision, against float64.

Five heads at the `cpu` preset's sizes, each a copy of the first with its weights perturbed by
0.5 % (the construction of tests/agent/test_original.py): the true reward is about 0.006. Rows:
the reward under bf16 autocast as peg computes it (the heads in float32), and the heads run
wholly in float32, bf16 (what autocast did to them before) and float16 (the original's
`mixed_float16`). Prints the mean reward, its relative error and the per-state correlation
with float64.

    .venv/bin/python benchmarks/head_precision.py [--states 4096]
"""

from __future__ import annotations

import argparse
import copy

import torch

from peg.behavior.actor_critic import frozen
from peg.behavior.explorer import Disagreement, _head_std
from peg.config import BehaviorConfig


def near_identical(heads: int = 5, seed: int = 0) -> Disagreement:
    """A `cpu`-sized ensemble whose heads differ by 0.5 % of their weights."""
    torch.manual_seed(seed)
    cfg = BehaviorConfig(ensemble=heads, units=200, layers=3)
    disagreement = Disagreement(feat_size=160, action_dim=2, stoch=32, cfg=cfg)
    with torch.no_grad():
        for w in disagreement.heads.weights:
            w.copy_(w[:1] * (1 + 5e-3 * torch.randn_like(w)))
    return disagreement


@torch.no_grad()
def rewards(disagreement: Disagreement, x: torch.Tensor) -> dict[str, torch.Tensor]:
    """The reward of each row of x in each precision, float64 first."""
    heads = disagreement.heads

    def wholly(dtype: torch.dtype) -> torch.Tensor:
        return _head_std(copy.deepcopy(heads).to(dtype)(x.to(dtype)))[0].double()

    out = {"float64": wholly(torch.float64)}
    with frozen(disagreement), torch.autocast("cpu", dtype=torch.bfloat16):
        out["peg under bf16 autocast"] = disagreement.reward(x).double()
    for name, dtype in (
        ("float32", torch.float32),
        ("bf16", torch.bfloat16),
        ("float16", torch.float16),
    ):
        out[f"heads in {name}"] = wholly(dtype)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, default=4096)
    args = parser.parse_args()
    disagreement = near_identical()
    x = torch.randn(args.states, 162, generator=torch.Generator().manual_seed(1))
    result = rewards(disagreement, x)
    truth = result["float64"]
    print(f"{'':>24}  mean reward  rel. error  correlation")
    for name, value in result.items():
        rel = float(value.mean() / truth.mean() - 1)
        corr = float(torch.corrcoef(torch.stack([value, truth]))[0, 1])
        print(f"{name:>24}  {float(value.mean()):11.5f}  {rel:+10.4f}  {corr:11.4f}")


if __name__ == "__main__":
    main()

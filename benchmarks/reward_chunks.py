"""CPU seconds of the disagreement reward alone, forward and backward, at sheeprl's XS sizes.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/reward_chunks.py LABEL

8 heads of one 256-unit layer on 15 x 1,024 imagined transitions (features 1,280, action 6,
predictions 1,024), the ensemble frozen as in the explorer's objective. Prints one JSON object:
the median of the last 5 of 7 calls, all 7, and the input gradient's norm (equal across
versions that compute the same function).
"""

from __future__ import annotations

import json
import statistics
import sys
import time

import torch

from peg.behavior.actor_critic import frozen
from peg.behavior.explorer import Disagreement
from peg.config import BehaviorConfig


def main() -> None:
    torch.manual_seed(0)
    disagreement = Disagreement(1280, 6, 1024, BehaviorConfig(ensemble=8, units=256, layers=1))
    feat = torch.randn(15, 1024, 1280, requires_grad=True)
    action = torch.randn(15, 1024, 6, requires_grad=True)
    times = []
    with frozen(disagreement):
        for _ in range(7):
            start = time.process_time()
            disagreement.reward(feat, action).sum().backward()
            times.append(time.process_time() - start)
    label = sys.argv[1] if len(sys.argv) > 1 else ""
    grad_norm = feat.grad.double().norm().item()
    print(
        json.dumps(
            {
                "label": label,
                "cpu_s": statistics.median(times[2:]),
                "all": times,
                "grad_norm": grad_norm,
            }
        )
    )


if __name__ == "__main__":
    main()

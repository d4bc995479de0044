"""`peg bench update` at sheeprl's Plan2Explore XS sizes, with CPU seconds and peak RSS.

The peg half of the side-by-side comparison in docs/results/speed.md ("Side by side with sheeprl
0.8.4 (XS sizes)"); the sheeprl half is benchmarks/sheeprl_update.py. It runs `peg.bench.
bench_update` with the flags in `XS_FLAGS` (the same as
`peg bench update <XS_FLAGS> --precision P --repeats N --json`) and also records, per update,
the process's CPU seconds (all threads), which a busy machine disturbs less than wall time.

    .venv/bin/python benchmarks/peg_xs_update.py --precision bf16 --repeats 5
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import sys
import time

# sheeprl's dreamer_v3_XS + p2e_dv3: batch 16 x 64, horizon 15, 8 ensemble members, recurrent
# 256, hidden 256, 256 units with one hidden layer in every MLP; imagination from every posterior
# state of the batch, one batch per update. peg's stochastic state is a continuous Gaussian: 1024
# dimensions give the same feature size (256 + 1024) as sheeprl's 32 x 32 one-hot, and the same
# ensemble target size. `walker`: a vector env whose episodes (150 steps) hold 64-step sequences
# (Point Maze's 50 do not).
XS_FLAGS = (
    "--env walker --preset paper --device cpu --batch 16 --seq-len 64 --no-recent-batch "
    "--model.deter 256 --model.stoch 1024 --model.hidden 256 --model.units 256 "
    "--model.layers 1 --behavior.units 256 --behavior.layers 1 --behavior.horizon 15 "
    "--behavior.ensemble 8 --behavior.imagine-starts 0"
)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--precision", choices=["fp32", "bf16"], default="fp32")
    parser.add_argument("--repeats", type=int, default=5, help="timed updates (median)")
    ns, rest = parser.parse_known_args()

    from sheeprl_update import rss_mib  # the same reading as sheeprl's side (no sheeprl import)

    from peg.agent import Agent
    from peg.bench import bench_update
    from peg.cli import parse_train_config

    cfg = parse_train_config([*XS_FLAGS.split(), "--precision", ns.precision, *rest])
    calls: list[tuple[float, float]] = []
    rss_before_first_update: list[float] = []
    original = Agent.train_step

    def timed(self, batch):
        if not calls:
            rss_before_first_update.append(rss_mib())
        start, cpu_start = time.perf_counter(), time.process_time()
        out = original(self, batch)
        calls.append((time.perf_counter() - start, time.process_time() - cpu_start))
        return out

    Agent.train_step = timed
    result = bench_update(cfg, warmup=1, repeats=ns.repeats)
    # bench_update: 1 warm-up call, `repeats` timed calls, then one under the FLOP counter.
    cpu = [c for _, c in calls[1 : 1 + ns.repeats]]
    result.update(
        flags=XS_FLAGS,
        cpu_sec_per_update=statistics.median(cpu),
        cpu_sec_per_update_all=cpu,
        rss_mib_before_first_update=rss_before_first_update[0],
        peak_rss_mib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    )
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())

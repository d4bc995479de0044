"""Seconds per update of sheeprl 0.8.4's Plan2Explore (DreamerV3) at its XS sizes, on CPU.

NOT part of peg and never imported by it: run it with the separate sheeprl virtual environment
(see docs/results/speed.md, "Side by side with sheeprl 0.8.4 (XS sizes)"):

    /work/sheeprl-venv/bin/python benchmarks/sheeprl_update.py --precision fp32 --json

It runs sheeprl's own `p2e_dv3_exploration` training entry point (hydra config
`exp=p2e_dv3_exploration algo=p2e_dv3` with the `dreamer_v3_XS` sizes) on sheeprl's continuous
dummy environment with a 9-dimensional vector observation and a 6-dimensional action (the shapes
of peg's `walker`), one environment, one gradient step per environment step. The module's
`train` function (world model, ensembles, exploration actor and both exploration critics, task
actor-critic, every optimiser step) is wrapped with a timer; the first `--warmup` calls are
dropped and the median of the rest is reported, with the process's peak RSS.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import sys
import tempfile
import time


def rss_mib() -> float:
    """Current resident set size of this process in MiB."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--precision", choices=["fp32", "bf16"], default="fp32")
    parser.add_argument("--warmup", type=int, default=2, help="untimed first updates")
    parser.add_argument("--updates", type=int, default=5, help="timed updates (median)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--learning-starts", type=int, default=128, help="random steps first")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    ns = parser.parse_args()

    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as peg sets for itself
    os.environ["OMP_NUM_THREADS"] = str(ns.threads)
    import sheeprl  # noqa: F401  (registers the algorithms)
    import sheeprl.algos.p2e_dv3.p2e_dv3_exploration as p2e
    import torch
    from hydra import compose, initialize_config_module
    from omegaconf import OmegaConf
    from sheeprl.cli import check_configs, run_algorithm
    from sheeprl.utils.utils import dotdict
    from torch.utils.flop_counter import FlopCounterMode

    torch.set_num_threads(ns.threads)
    times: list[float] = []
    cpu_times: list[float] = []  # CPU seconds of the process (all threads) per update
    rss_at_first_update: list[float] = []
    original_train = p2e.train

    flops: list[int] = []
    peak_before_flops: list[float] = []

    def timed_train(*args, **kwargs):
        if not rss_at_first_update:
            rss_at_first_update.append(rss_mib())
        if len(times) == ns.warmup + ns.updates:
            # One more update, untimed, under PyTorch's FLOP counter (as `peg bench update`).
            peak_before_flops.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
            counter = FlopCounterMode(display=False)
            with counter:
                original_train(*args, **kwargs)
            flops.append(counter.get_total_flops())
            return
        start, cpu_start = time.perf_counter(), time.process_time()
        original_train(*args, **kwargs)
        times.append(time.perf_counter() - start)
        cpu_times.append(time.process_time() - cpu_start)

    p2e.train = timed_train
    # Training starts at step `learning_starts` with one gradient step per environment step: the
    # timed updates and one more for the FLOP count.
    total = ns.learning_starts + ns.warmup + ns.updates
    logdir = tempfile.mkdtemp(prefix="sheeprl-bench-")
    overrides = [
        "exp=p2e_dv3_exploration",
        "algo=p2e_dv3",
        # The XS sizes of dreamer_v3_XS.yaml (dense units 256, one MLP layer, recurrent 256,
        # hidden 256; stochastic 32 x 32 from dreamer_v3.yaml), 8 ensembles from p2e_dv3.yaml.
        "algo.dense_units=256",
        "algo.mlp_layers=1",
        "algo.world_model.recurrent_model.recurrent_state_size=256",
        "algo.world_model.transition_model.hidden_size=256",
        "algo.world_model.representation_model.hidden_size=256",
        "algo.world_model.stochastic_size=32",
        "algo.world_model.discrete_size=32",
        "algo.ensembles.n=8",
        "algo.horizon=15",
        "algo.per_rank_batch_size=16",
        "algo.per_rank_sequence_length=64",
        "algo.replay_ratio=1",
        f"algo.learning_starts={ns.learning_starts}",
        f"algo.total_steps={total}",
        "algo.run_test=False",
        "algo.cnn_keys.encoder=[]",
        "algo.cnn_keys.decoder=[]",
        "algo.mlp_keys.encoder=[state]",
        "algo.mlp_keys.decoder=[state]",
        "env=dummy",
        "env.id=continuous_dummy",
        "env.wrapper._target_=sheeprl.envs.dummy.ContinuousDummyEnv",
        "~env.wrapper.id",
        "+env.wrapper.vector_shape=[9]",
        "+env.wrapper.action_dim=6",
        "env.num_envs=1",
        "env.sync_env=True",
        "env.capture_video=False",
        "buffer.size=4096",
        "buffer.memmap=False",
        "buffer.checkpoint=False",
        "checkpoint.every=0",
        "checkpoint.save_last=False",
        "metric.log_level=0",
        "model_manager.disabled=True",
        f"num_threads={ns.threads}",
        "fabric.accelerator=cpu",
        f"fabric.precision={'bf16-mixed' if ns.precision == 'bf16' else '32-true'}",
        f"log_root={logdir}",
    ]
    with initialize_config_module("sheeprl.configs", version_base="1.3"):
        cfg = compose("config", overrides=overrides)
    cfg = dotdict(OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True))
    check_configs(cfg)
    run_algorithm(cfg)

    timed = times[ns.warmup :]
    result = {
        "library": "sheeprl 0.8.4",
        "algo": "p2e_dv3_exploration",
        "sizes": "dreamer_v3_XS (dense 256, 1 MLP layer, recurrent 256, hidden 256, stoch 32x32)",
        "env": "ContinuousDummyEnv, state vector 9, action 6",
        "precision": ns.precision,
        "fabric_precision": cfg.fabric.precision,
        "float32_matmul_precision": cfg.float32_matmul_precision,
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
        "batch": [cfg.algo.per_rank_batch_size, cfg.algo.per_rank_sequence_length],
        "horizon": cfg.algo.horizon,
        "ensembles": cfg.algo.ensembles.n,
        "updates_total": len(times),
        "warmup": ns.warmup,
        "sec_per_update": statistics.median(timed) if timed else None,
        "sec_per_update_all": times,
        "cpu_sec_per_update": statistics.median(cpu_times[ns.warmup :]) if timed else None,
        "cpu_sec_per_update_all": cpu_times,
        "flops": flops[0] if flops else None,
        "rss_mib_before_first_update": rss_at_first_update[0] if rss_at_first_update else None,
        "peak_rss_mib_timed_updates": peak_before_flops[0] if peak_before_flops else None,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    if ns.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:>28}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

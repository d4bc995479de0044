"""`peg bench update`: time one full update and compare it with the machine's matmul rate."""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from peg.agent import Agent, obs_spec
from peg.config import Config
from peg.device import pick_device, resolve_precision
from peg.envs.registry import make_env


def matmul_rate(device: torch.device, precision: str, size: int = 1024, repeats: int = 10) -> float:
    """Measured FLOP/s of square matrix products at `precision` (median of `repeats`)."""
    dtype = torch.bfloat16 if precision == "bf16" else torch.float32
    a = torch.randn(size, size, device=device, dtype=dtype)
    b = torch.randn(size, size, device=device, dtype=dtype)
    times = []
    for i in range(repeats + 2):
        _sync(device)
        start = time.perf_counter()
        a @ b
        _sync(device)
        if i >= 2:
            times.append(time.perf_counter() - start)
    return 2 * size**3 / statistics.median(times)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def synthetic_batch(cfg: Config, env: Any, device: torch.device) -> dict[str, torch.Tensor]:
    """A replay-shaped batch of random observations inside the observation bounds."""
    rng = np.random.default_rng(0)
    space = env.observation_space[env.obs_key]
    shape = (cfg.batch, cfg.seq_len, *space.shape)
    if space.dtype == np.uint8:
        obs = rng.integers(0, 256, shape, dtype=np.uint8)
    else:
        obs = rng.uniform(space.low, space.high, shape).astype(np.float32)
    is_first = np.zeros((cfg.batch, cfg.seq_len), bool)
    is_first[:, 0] = True
    return {
        "obs": torch.as_tensor(obs, device=device),
        "action": torch.as_tensor(
            rng.uniform(-1, 1, (cfg.batch, cfg.seq_len, env.action_space.shape[0])),
            dtype=torch.float32,
            device=device,
        ),
        "is_first": torch.as_tensor(is_first, device=device),
    }


def bench_update(cfg: Config, warmup: int = 1, repeats: int = 5) -> dict[str, Any]:
    """Seconds per update (median after warm-up), its FLOPs and the achieved matmul fraction.

    One update = world model, achiever rollout + temporal distance, ensemble, explorer rollout,
    with all optimiser steps; with `recent_batch` the trainer does it twice per update.
    """
    device = pick_device(cfg.device)
    precision = resolve_precision(cfg.precision, device)
    env = make_env(cfg.env)
    torch.manual_seed(cfg.seed)
    agent = Agent(obs_spec(env), cfg, device, precision)
    batch = synthetic_batch(cfg, env, device)
    batches = 2 if cfg.recent_batch else 1
    for _ in range(warmup):
        agent.train_step(batch)
    times = []
    for _ in range(repeats):
        _sync(device)
        start = time.perf_counter()
        for _ in range(batches):
            agent.train_step(batch)
        _sync(device)
        times.append(time.perf_counter() - start)
    counter = FlopCounterMode(display=False)
    with counter:
        agent.train_step(batch)
    flops = counter.get_total_flops() * batches
    rates = {p: matmul_rate(device, p) for p in ("fp32", "bf16")}
    sec = statistics.median(times)
    return {
        "env": cfg.env,
        "preset": list(cfg.preset),
        "precision": precision,
        "device": str(device),
        "threads": torch.get_num_threads(),
        "batch": [cfg.batch, cfg.seq_len],
        "batches_per_update": batches,
        "sec_per_update": sec,
        "sec_per_update_all": times,
        "flops": flops,
        "fp32_flops_per_s": rates["fp32"],
        "bf16_flops_per_s": rates["bf16"],
        "flop_floor_s": flops / rates[precision],
        "achieved_fraction": (flops / rates[precision]) / sec,
    }

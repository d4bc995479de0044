"""`peg bench`: one full update against the machine's matmul rate, goal-picker latency, and
environment steps per second."""

from __future__ import annotations

import resource
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from peg.agent import Agent, obs_spec
from peg.config import Config
from peg.device import pick_device, resolve_precision
from peg.envs.registry import env_info, make_env


def matmul_rate(
    device: torch.device, precision: str, size: int | None = None, repeats: int = 10
) -> float:
    """Measured FLOP/s of square matrix products at `precision` (median of `repeats`). Default
    size 1024 on CPU, 8192 on a GPU: a 1024 product takes microseconds there, so the host
    timer would measure the launch and the synchronisation instead."""
    size = size or (8192 if device.type == "cuda" else 1024)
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


def peak_memory_mib(device: torch.device) -> tuple[float, str]:
    """The run's peak memory so far and what it is: the CUDA allocator's peak on a GPU, else
    the process's peak resident set (Linux reports `ru_maxrss` in KiB)."""
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device) / 2**20, "cuda_allocated"
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "process_rss"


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
    times, cpu_times = [], []
    for _ in range(repeats):
        _sync(device)
        start, cpu_start = time.perf_counter(), time.process_time()
        for _ in range(batches):
            agent.train_step(batch)
        _sync(device)
        times.append(time.perf_counter() - start)
        cpu_times.append(time.process_time() - cpu_start)
    # Read before the FLOP count, whose pass raised the XS peak RSS (docs/results/speed.md).
    peak_mib, peak_of = peak_memory_mib(device)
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
        # CPU seconds of this process: with one thread, less inflated by other jobs than wall time.
        "cpu_sec_per_update": statistics.median(cpu_times),
        "compile": cfg.compile,
        "flops": flops,
        "fp32_flops_per_s": rates["fp32"],
        "bf16_flops_per_s": rates["bf16"],
        "flop_floor_s": flops / rates[precision],
        "achieved_fraction": (flops / rates[precision]) / sec,
        "peak_memory_mib": peak_mib,
        "peak_memory_of": peak_of,
    }


def _timed(fn: Any, *args: Any) -> float:
    start = time.perf_counter()
    fn(*args)
    return (time.perf_counter() - start) * 1e3


def steps_per_second(step: Callable[[], None], steps_per_call: int, min_time: float = 1.0) -> float:
    """Call `step` repeatedly for at least `min_time` seconds (after one warm-up call); return
    steps per second."""
    step()
    calls, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < min_time:
        for _ in range(10):
            step()
        calls += 10
    return calls * steps_per_call / elapsed


def env_stepper(
    name: str, render: bool = False, seed: int = 0, **kwargs: Any
) -> Callable[[], None]:
    """One random-action step of a fresh `name` env (made with `kwargs`) per call, resetting
    when an episode ends; `render`: also a 64x64 `render_frame()` every step (MuJoCo state
    envs)."""
    env = make_env(name, **kwargs)
    env.reset(seed=seed)
    env.action_space.seed(seed)

    def step() -> None:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if render:
            env.render_frame()
        if terminated or truncated:
            env.reset()

    return step


def bench_env(cfg: Config, min_time: float = 2.0) -> dict[str, Any]:
    """Random-action env steps per second of `cfg.env`, single env; for a state env that can
    render, also with one 64x64 frame per step (what a pixel variant pays). The env is made
    with the config's arguments (``--pointmaze.layout``, ``--gym.kwargs``)."""
    from peg.run.env_config import env_kwargs

    kwargs = env_kwargs(cfg)
    pixel = env_info(cfg.env).obs_kind == "image"
    env = make_env(cfg.env, **kwargs)
    can_render = not pixel and hasattr(env, "render_frame")
    env.close()
    result: dict[str, Any] = {
        "env": cfg.env,
        "observation": "pixel" if pixel else "state",
        "steps_per_s": steps_per_second(env_stepper(cfg.env, **kwargs), 1, min_time),
    }
    if can_render:
        result["steps_per_s_with_frame"] = steps_per_second(
            env_stepper(cfg.env, render=True, **kwargs), 1, min_time
        )
    return result


def random_replay(env_name: str, steps: int, seed: int = 0, **kwargs: Any) -> Any:
    """An in-memory replay of random-action episodes (at least `steps` steps) of `env_name`
    made with `kwargs` (e.g. a Point Maze ``layout``)."""
    from peg.replay import Replay
    from peg.run.driver import rollout
    from peg.run.schedules import EpisodePlan

    envs = [make_env(env_name, **kwargs) for _ in range(8)]
    replay = Replay(10 * steps)
    rng = np.random.default_rng(seed)
    plans = [EpisodePlan(achiever_first=True, hand_over=True)] * len(envs)
    goal = envs[0].eval_goals()[0]
    while replay.num_steps < steps:
        seeds = rng.integers(2**31, size=len(envs))
        for ep in rollout(envs, None, plans, lambda i, lat, s: goal, seeds, rng=rng):
            replay.add(ep)
    return replay


def bench_pickers(
    cfg: Config, repeats: int = 5, novelty_sizes: tuple[int, ...] = (1_000, 10_000, 100_000)
) -> list[dict[str, Any]]:
    """Per-pick latency of every goal picker and its share of the training loop's time.

    `ms_per_pick` is amortised over the picker's cycle: the PEG planner searches once every
    `planner.research_every` picks and samples its Gaussian in between; MEGA and Skew-Fit refit
    their KDE every `density.refit_every` picks. `loop_share` = pick time / (pick time + one
    training episode), where a training episode costs `episode_length / train_every` updates
    (timed with `bench_update` in the same run) plus collecting it with the agent (timed too).
    """
    from peg.goals.base import PickContext
    from peg.goals.registry import make_picker, picker_names
    from peg.run.driver import HandOver, rollout
    from peg.run.schedules import EpisodePlan

    device = pick_device(cfg.device)
    precision = resolve_precision(cfg.precision, device)
    env = make_env(cfg.env)
    torch.manual_seed(cfg.seed)
    agent = Agent(obs_spec(env), cfg, device, precision)
    replay = random_replay(cfg.env, 10_000, cfg.seed)
    obs, info = env.reset(seed=cfg.seed)
    latent = agent.observe(agent.initial(1), obs[env.obs_key][None], np.ones(1, bool))

    def context() -> PickContext:
        return PickContext(agent, env, replay, latent, info["state"], np.random.default_rng(0))

    sec_per_update = bench_update(cfg, warmup=1, repeats=1)["sec_per_update"]
    envs = [make_env(cfg.env) for _ in range(cfg.envs)]
    plans = [EpisodePlan(achiever_first=True, hand_over=True)] * len(envs)
    ge = cfg.go_explore
    goal = env.eval_goals()[0]
    collect_ms = _timed(
        rollout,
        envs,
        agent,
        plans,
        lambda i, lat, s: goal,
        list(range(len(envs))),
        HandOver(ge.goal_steps, ge.subgoal_threshold),
    ) / len(envs)
    episode_ms = env.episode_length / cfg.train_every * sec_per_update * 1e3 + collect_ms
    cycles = {
        "peg": cfg.planner.research_every,
        "mega": cfg.density.refit_every,
        "skewfit": cfg.density.refit_every,
    }

    def measure(name: str, picker: Any, extra: dict[str, Any]) -> dict[str, Any]:
        ctx = context()
        first = _timed(picker.pick, ctx)  # includes a search / KDE fit where the picker has one
        steady = float(np.median([_timed(picker.pick, ctx) for _ in range(repeats)]))
        cycle = cycles.get(name, 1)
        per_pick = (first + (cycle - 1) * steady) / cycle if cycle > 1 else steady
        return {
            "picker": name,
            **extra,
            "ms_per_pick": per_pick,
            "ms_first_pick": first,
            "ms_steady_pick": steady,
            "cycle": cycle,
            "loop_share": per_pick / (per_pick + episode_ms),
        }

    rows = [measure(n, make_picker(n, cfg, env), {}) for n in picker_names() if n != "novelty"]
    rng = np.random.default_rng(cfg.seed)
    for size in novelty_sizes:
        cfg.novelty.buffer_size = size
        picker = make_picker("novelty", cfg, env)
        for point in rng.uniform(env.goal_low, env.goal_high, (size, len(env.goal_low))):
            picker.buffer.add(point.astype(np.float32))
        picker.pick(context())  # builds the nearest-neighbour index once, as in a long run
        rows.append(measure("novelty", picker, {"buffer": size}))
    for row in rows:
        row.update(episode_ms=episode_ms, sec_per_update=sec_per_update, preset=list(cfg.preset))
    return rows

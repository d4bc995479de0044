"""Goal-picker speed: milliseconds per pick (median of repetitions).

Novelty at buffers of 1e3, 1e4 and 1e5 2-D goals (paper defaults: |X| = 10, k = 5, 2 generations,
FIFO, the buffer full so every pick replaces its oldest goal); the last column is the scoring of
one pick's generations by brute force over the whole buffer, for comparison. MEGA and Skew-Fit at
the paper settings (KDE on 10,000 states, 10,000 candidates) on a replay of 10,000 random Point
Maze states, exact and with ``density.rtol=1e-4``.

Run: .venv/bin/python benchmarks/picker_speed.py [--repeats N]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from peg.config import base_config
from peg.envs.registry import make_env
from peg.goals.base import PickContext
from peg.goals.novelty import novelty_scores
from peg.goals.registry import make_picker
from peg.replay import Replay
from peg.run.driver import rollout
from peg.run.schedules import EpisodePlan


def times_ms(fn: Callable[..., object], repeats: int, *args: object) -> np.ndarray:
    """Milliseconds of each of `repeats` calls fn(*args)."""
    out = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn(*args)
        out.append((time.perf_counter() - start) * 1e3)
    return np.array(out)


def random_replay(env_name: str, steps: int) -> Replay:
    envs = [make_env(env_name) for _ in range(4)]
    replay = Replay(10 * steps)
    rng = np.random.default_rng(0)
    plans = [EpisodePlan(achiever_first=True, hand_over=True)] * len(envs)
    while replay.num_steps < steps:
        seeds = rng.integers(2**31, size=len(envs))
        for ep in rollout(envs, None, plans, lambda i, lat, s: np.zeros(2), seeds, rng=rng):
            replay.add(ep)
    return replay


def bench_novelty(repeats: int) -> None:
    env = make_env("pointmaze")
    _, info = env.reset(seed=0)
    print("novelty (|X| 10, k 5, 2 generations, fifo, full buffer of 2-D goals)")
    print(f"{'buffer':>8} {'pick median ms':>15} {'pick mean ms':>13} {'brute scoring ms':>17}")
    for size in (1_000, 10_000, 100_000):
        cfg = base_config("pointmaze", ("paper",))
        cfg.novelty.buffer_size = size
        picker = make_picker("novelty", cfg, env)
        rng = np.random.default_rng(0)
        for goal in rng.uniform(env.goal_low, env.goal_high, (size, 2)):
            picker.buffer.add(goal)
        ctx = PickContext(None, env, Replay(1), None, info["state"], rng)  # type: ignore[arg-type]
        picker.pick(ctx)  # builds the k-d tree
        # Enough picks that the mean includes the amortised tree rebuilds (one per size // 64).
        picks = times_ms(picker.pick, max(repeats, size // 32), ctx)
        points = rng.uniform(env.goal_low, env.goal_high, (10, 2))
        scoring = times_ms(novelty_scores, repeats, points, picker.buffer.items(), 5)
        brute_ms = np.median(scoring) * cfg.novelty.generations
        print(f"{size:>8} {np.median(picks):>15.3f} {picks.mean():>13.3f} {brute_ms:>17.3f}")


def bench_density(repeats: int) -> None:
    env = make_env("pointmaze")
    _, info = env.reset(seed=0)
    replay = random_replay("pointmaze", 10_000)
    print(f"\nmega / skewfit (KDE on 10,000 of {replay.num_steps} random states, 10,000 scored)")
    print(f"{'picker':>8} {'rtol':>6} {'refit pick ms':>14} {'pick median ms':>15}")
    for name in ("mega", "skewfit"):
        for rtol in (0.0, 1e-4):
            cfg = base_config("pointmaze", ("paper",))
            cfg.density.rtol = rtol
            picker = make_picker(name, cfg, env)
            rng = np.random.default_rng(0)
            ctx = PickContext(None, env, replay, None, info["state"], rng)  # type: ignore[arg-type]
            refit = times_ms(picker.pick, 1, ctx)[0]
            picks = times_ms(picker.pick, repeats, ctx)
            print(f"{name:>8} {rtol:>6g} {refit:>14.1f} {np.median(picks):>15.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed picks per setting")
    args = parser.parse_args()
    bench_novelty(max(args.repeats, 100))
    bench_density(args.repeats)


if __name__ == "__main__":
    main()

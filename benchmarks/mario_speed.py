"""Speed of the mario env: agent steps per second with uniform random actions (needs the extra)."""

from __future__ import annotations

import time

import numpy as np

from peg.envs.registry import make_env

env = make_env("mario")
rng = np.random.default_rng(0)
env.reset(seed=0)
n, t = 0, time.perf_counter()
while n < 300:
    _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 7).astype(np.float32))
    n += 1
    if term or trunc:
        env.reset()
dt = time.perf_counter() - t
print(f"{n / dt:.1f} agent steps/s, {4 * n / dt:.0f} emulator frames/s")

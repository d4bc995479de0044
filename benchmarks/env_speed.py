"""Environment speed: env steps/s of the Point Maze core and of each gymnasium env.

Run: .venv/bin/python benchmarks/env_speed.py
(The MuJoCo rows need the `mujoco` extra and are left out without it.) One env's rates alone:
`peg bench env --env NAME`.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable

import numpy as np

from peg.bench import env_stepper, steps_per_second
from peg.envs.pointmaze import MAX_ACTION, PointMazeCore


def core_stepper(n: int, pixel: bool) -> Callable[[], None]:
    core = PointMazeCore()
    rng = np.random.default_rng(0)
    deltas = rng.uniform(-MAX_ACTION, MAX_ACTION, size=(64, n, 2))
    pos = np.zeros((n, 2))
    t = 0

    def step() -> None:
        nonlocal pos, t
        pos = core.step(pos, deltas[t % len(deltas)], rng)
        if pixel:
            core.render(pos, 64)
        t += 1

    return step


def mujoco_available() -> bool:
    # Not imported here: peg's MuJoCo modules must be the first to import mujoco (they choose the
    # headless GL backend).
    return importlib.util.find_spec("mujoco") is not None


def main() -> None:
    rows = []
    for pixel in (False, True):
        for n in (1, 16, 256):
            kind = "pixel (64x64 render)" if pixel else "state"
            rows.append(
                (f"`PointMazeCore`, N={n}", kind, steps_per_second(core_stepper(n, pixel), n))
            )
    for name in ("pointmaze", "pointmaze-pixel"):
        kind = "pixel (64x64 render)" if name.endswith("pixel") else "state"
        rows.append((f"`make_env({name!r})`, single", kind, steps_per_second(env_stepper(name), 1)))
    if mujoco_available():
        for name in ("walker", "antmaze", "stack3"):
            for render in (False, True):
                kind = "state + 64x64 frame" if render else "state"
                rate = steps_per_second(env_stepper(name, render), 1, min_time=3.0)
                rows.append((f"`make_env({name!r})`, single", kind, rate))
        rate = steps_per_second(env_stepper("stack3-pixel"), 1, min_time=3.0)
        rows.append(("`make_env('stack3-pixel')`, single", "pixel (64x64 render)", rate))
    print("| simulator | observation | env steps/s |")
    print("|---|---|---:|")
    for sim, kind, rate in rows:
        print(f"| {sim} | {kind} | {rate:,.0f} |")


if __name__ == "__main__":
    main()

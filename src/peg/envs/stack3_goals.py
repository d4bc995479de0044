"""The 15 evaluation goals of 3-Block Stack, built by placing the cubes in simulation.

Each goal is a raw layout (`goal_layouts`) simulated for 0.5 s with the gripper holding its pose;
the settled state is the goal, and the layout must be at rest (every cube slower than 1 mm/s and
within 2 mm of where it was placed) or the build fails. Goals are computed on first use and
cached (15 x 250 physics steps, about 0.1 s), not stored: they always match the model, and
MuJoCo is deterministic, so the same installation always gives the same goals.

Order (indices are the ``eval/success/goal_<i>`` metrics):

- 0-2 **pick**: cube 0, 1, 2 held in the closed gripper at the centre (1.33, 0.75, 0.55), the
  others at their start.
- 3-8 **two-cube towers** (bottom, top) = (0,1) (0,2) (1,0) (1,2) (2,0) (2,1): the top cube on
  the bottom cube at the bottom's start, the third at its start.
- 9-14 **three-cube towers** (bottom, middle, top), the 6 orders in the same lexicographic
  sequence, at the bottom cube's start: the ``towers3`` group, the paper's likely metric.

In the tower goals the gripper is open 6 cm above the top cube's centre (fingertips 1.5 cm
above it).
"""

from __future__ import annotations

import functools
from itertools import permutations

import numpy as np

from peg.envs.stack3 import (
    BLOCK_HALF,
    BLOCK_X,
    FINGER_OPEN,
    NUM_BLOCKS,
    TABLE_TOP,
    Stack3Sim,
    normalize,
    start_state,
)

PICK_POINT = (1.33, 0.75, 0.55)
GRIPPER_ABOVE_TOP = 0.06
SETTLE_STEPS = 250
REST_SPEED = 1e-3
REST_DRIFT = 0.002
GOAL_GROUPS = {"pick": range(0, 3), "towers2": range(3, 9), "towers3": range(9, 15)}


def _block_slice(b: int) -> slice:
    return slice(5 + 3 * b, 8 + 3 * b)


def tower_layout(order: tuple[int, ...]) -> np.ndarray:
    """The raw layout of a tower of cubes ``order`` (bottom first) at the bottom cube's start,
    the other cubes at their start, the gripper open above the top."""
    raw = start_state()
    y = raw[_block_slice(order[0])][1]
    for level, b in enumerate(order):
        # 0.1 mm of clearance per level: the cubes drop onto each other instead of starting in
        # contact penetration.
        raw[_block_slice(b)] = (BLOCK_X, y, TABLE_TOP + BLOCK_HALF * (2 * level + 1) + 1e-4 * level)
    top_z = raw[_block_slice(order[-1])][2]
    raw[:3] = (BLOCK_X, y, top_z + GRIPPER_ABOVE_TOP)
    raw[3:5] = FINGER_OPEN
    return raw


def pick_layout(block: int) -> np.ndarray:
    """The raw layout of ``block`` held between closed fingers at the pick point."""
    raw = start_state()
    raw[:3] = PICK_POINT
    raw[3:5] = BLOCK_HALF
    raw[_block_slice(block)] = PICK_POINT
    return raw


def goal_layouts() -> list[tuple[np.ndarray, bool]]:
    """(raw layout, fingers closed) of the 15 goals in order."""
    towers2 = list(permutations(range(NUM_BLOCKS), 2))
    towers3 = list(permutations(range(NUM_BLOCKS)))
    return (
        [(pick_layout(b), True) for b in range(NUM_BLOCKS)]
        + [(tower_layout(order), False) for order in towers2]
        + [(tower_layout(order), False) for order in towers3]
    )


def settle(sim: Stack3Sim, raw: np.ndarray, closed: bool) -> np.ndarray:
    """Place ``raw``, simulate 0.5 s (fingers squeezing when ``closed``) and return the settled
    raw state; raises RuntimeError when the cubes are not at rest where they were placed."""
    sim.set_raw_state(raw)
    if closed:
        sim.data.ctrl[3:5] = 0.0
    sim.physics_steps(SETTLE_STEPS)
    settled = sim.raw_state()
    drift = np.abs(settled[5:] - raw[5:]).max()
    if sim.block_speed() > REST_SPEED or drift > REST_DRIFT:
        raise RuntimeError(
            f"stack3 goal layout not at rest: speed {sim.block_speed():.2g}, drift {drift:.2g} m"
        )
    return settled


@functools.cache
def _goals() -> np.ndarray:
    sim = Stack3Sim()
    goals = np.stack([normalize(settle(sim, raw, closed)) for raw, closed in goal_layouts()])
    goals.flags.writeable = False
    return goals


def eval_goals() -> np.ndarray:
    """The 15 goals (15, 14) float32, normalised (a fresh copy)."""
    return _goals().copy()

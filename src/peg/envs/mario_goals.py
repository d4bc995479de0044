"""Script the 11 Mario goals: ``python -m peg.envs.mario_goals [--out PATH]``.

The emulator is deterministic, so a goal is an action sequence from reset plus the frame and state
it reaches. One scripted run plays World 1-1 by a greedy search over short run/jump chunks (each
chunk tried from an emulator snapshot; the one with the largest x that does not lose a life is
kept), touches the flagpole and plays on into World 1-2. The goals are points along that one run:
goals 0-9 at the first steps past evenly spaced x positions of World 1-1 (goal 9: the last step
before the flagpole is touched), goal 10 the first step in World 1-2 with Mario under control.

Stored (``peg/data/mario_goals.npz``): ``actions`` (the run's discrete actions), ``steps`` (the
agent step count from reset of each goal), ``frames`` (11, 64, 64, 3) uint8 and ``states`` (11, 4).
`replay_goals` replays the stored actions and returns frames and states, for the test that checks
the stored frames are exact.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from peg.envs.mario import MarioCore, load_goals, resize_frame, state_vector

CHUNK = 6  # agent steps per searched chunk
# SIMPLE_MOVEMENT indices: 0 NOOP, 1 right, 2 right+A, 3 right+B, 4 right+A+B, 5 A, 6 left.
CANDIDATES: tuple[tuple[int, ...], ...] = (
    (3,) * CHUNK,
    *((4,) * k + (3,) * (CHUNK - k) for k in range(1, CHUNK + 1)),
    (3,) + (4,) * (CHUNK - 1),
    (1,) * CHUNK,
    *((2,) * k + (1,) * (CHUNK - k) for k in (2, 4, 6)),
    (0,) * CHUNK,
    (6,) * CHUNK,
)
NUM_GOALS = 11
FIRST_GOAL_X = 150.0
MAX_STEPS = 2000


def _try(core: MarioCore, chunk: tuple[int, ...]) -> tuple[float, bool, bool]:
    """Play ``chunk`` from the snapshot; returns (final x, died, flag)."""
    core.nes._restore()
    core.nes.done = False
    info = core.nes._get_info()
    for a in chunk:
        _, info, died, flag = core.step(a)
        if died:
            return -1.0, True, False
        if flag:
            return float(info["x_pos"]), False, True
    return float(info["x_pos"]), False, False


def _restore_to(chunks: list[int]) -> MarioCore:
    """A fresh emulator (``reset`` would restore the search's snapshot, not the start) that has
    played the committed chunks, snapshotted there."""
    core = MarioCore()
    core.reset()
    for c in chunks:
        for a in CANDIDATES[c]:
            core.step(a)
    core.nes._backup()
    return core


def search_actions() -> list[int]:
    """The greedy World 1-1 run and its continuation into World 1-2 (discrete actions). When
    every chunk loses a life, the search backtracks one chunk and bans the choice made there."""
    core = MarioCore()
    core.reset()
    chunks: list[int] = []
    banned: dict[int, set[int]] = {}
    core.nes._backup()
    while len(chunks) * CHUNK < MAX_STEPS:
        ban = banned.setdefault(len(chunks), set())
        results = [
            _try(core, c) if i not in ban else (-1.0, True, False) for i, c in enumerate(CANDIDATES)
        ]
        flags = [i for i, r in enumerate(results) if r[2]]
        best = flags[0] if flags else int(np.argmax([r[0] for r in results]))
        if results[best][1]:  # every chunk dies here: back up one chunk
            banned.pop(len(chunks))
            if not chunks:
                raise RuntimeError("no chunk survives from reset")
            banned[len(chunks) - 1].add(chunks.pop())
            core = _restore_to(chunks)
            continue
        chunks.append(best)
        if flags:
            break
        _restore_to_snapshot_after(core, CANDIDATES[best])
    else:
        raise RuntimeError("no flag within the step limit")
    actions = [a for c in chunks for a in CANDIDATES[c]]
    # Cut the last chunk at the flag, then play on (holding right) until Mario moves under
    # control in World 1-2.
    core = MarioCore()
    core.reset()
    played = []
    for a in actions:
        _, info, _, flag = core.step(a)
        played.append(a)
        if flag:
            break
    while len(played) < MAX_STEPS:
        _, info, _, _ = core.step(1)
        played.append(1)
        if info["stage"] == 2 and info["x_pos"] > 60:
            return played
    raise RuntimeError("World 1-2 not reached within the step limit")


def _restore_to_snapshot_after(core: MarioCore, chunk: tuple[int, ...]) -> None:
    """From the snapshot, play ``chunk`` and snapshot again."""
    core.nes._restore()
    core.nes.done = False
    for a in chunk:
        core.step(a)
    core.nes._backup()


def replay(actions: list[int] | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Replay from reset: frames (T+1, 64, 64, 3), states (T+1, 4), flag (T+1,) per agent step
    (index 0 is the reset)."""
    core = MarioCore()
    screen, info = core.reset()
    frames, states, flags = [resize_frame(screen)], [state_vector(info)], [False]
    for a in actions:
        screen, info, _, flag = core.step(int(a))
        frames.append(resize_frame(screen))
        states.append(state_vector(info))
        flags.append(flag)
    return np.stack(frames), np.stack(states), np.asarray(flags)


def pick_steps(states: np.ndarray, flags: np.ndarray) -> np.ndarray:
    """Goal steps: 9 evenly spaced x positions in World 1-1 up to the flagpole, the last step
    before the flag is touched, the last step (World 1-2)."""
    # The step that touches the flag already shows World 1-2's intro (the NES env skips the flag
    # animation inside that step), so the flagpole goal is the step before it.
    pole_step = int(np.argmax(flags)) - 1
    pole_x = float(states[pole_step, 0])
    steps = []
    for x in np.linspace(FIRST_GOAL_X, pole_x, NUM_GOALS - 1)[:-1]:
        steps.append(int(np.argmax(states[:pole_step, 0] >= x)))
    steps += [pole_step, len(states) - 1]
    return np.asarray(steps, np.int64)


def replay_goals(actions: np.ndarray, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frames and states at ``steps`` of a replay of ``actions`` (up to the last goal step)."""
    frames, states, _ = replay(actions[: int(steps.max())])
    return frames[steps], states[steps]


def generate(actions: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The goal data; ``actions`` given: only the goal picking along them (no search)."""
    if actions is None:
        actions = np.asarray(search_actions(), np.int64)
    frames, states, flags = replay(actions)
    steps = pick_steps(states, flags)
    return {"actions": actions, "steps": steps, "frames": frames[steps], "states": states[steps]}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = Path(__file__).resolve().parents[1] / "data" / "mario_goals.npz"
    parser.add_argument("--out", type=Path, default=default)
    args = parser.parse_args(argv)
    data = generate()
    np.savez_compressed(args.out, **data)
    print(f"{args.out}: {len(data['actions'])} actions, goal steps {data['steps'].tolist()}")
    for i, s in enumerate(data["states"]):
        print(f"goal {i}: x={s[0]:.0f} y={s[1]:.0f} world={s[2]:.0f} stage={s[3]:.0f}")


if __name__ == "__main__":
    main()

__all__ = ["generate", "load_goals", "replay", "replay_goals"]

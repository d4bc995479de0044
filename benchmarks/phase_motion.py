"""How far each phase of Go-Explore episodes moves the point, from a run's replay files.

    python benchmarks/phase_motion.py RUN_DIR [--bins 4]

For the training episodes in `--bins` equal spans (prefill included in the first), prints per
span: the achiever phase's net displacement (start to hand-over) and mean |action|, the
explorer phase's net displacement (hand-over to the end), its path length (sum of step lengths)
and mean |action|, and the farthest distance from the start. An explorer whose path is many
times its net displacement moves fast without getting anywhere (it oscillates). For reference,
the last line is uniformly random actions over the same number of steps: the second halves of
the random prefill episodes (the run's `prefill` env steps, from its config.yaml).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import yaml

from peg.report.figures import episode_files, read_episode_file


def phase_motion(episode: dict[str, np.ndarray]) -> dict[str, float]:
    """Motion of one episode's achiever and explorer phases (NaN where a phase is absent)."""
    states, actions, achiever = episode["state"], episode["action"], episode["achiever"]
    explorer_rows = np.flatnonzero(~achiever)
    hand_over = int(explorer_rows[0]) - 1 if len(explorer_rows) else len(states) - 1
    out = {
        "achiever_displacement": float(np.linalg.norm(states[hand_over] - states[0])),
        "achiever_abs_action": float(np.abs(actions[1 : hand_over + 1]).mean())
        if hand_over > 0
        else np.nan,
        "max_distance_from_start": float(np.linalg.norm(states - states[0], axis=1).max()),
        "explorer_displacement": np.nan,
        "explorer_path": np.nan,
        "explorer_abs_action": np.nan,
    }
    if len(explorer_rows):
        tail = states[hand_over:]
        out["explorer_displacement"] = float(np.linalg.norm(tail[-1] - tail[0]))
        out["explorer_path"] = float(np.linalg.norm(np.diff(tail, axis=0), axis=1).sum())
        out["explorer_abs_action"] = float(np.abs(actions[explorer_rows]).mean())
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("run", type=Path)
    parser.add_argument("--bins", type=int, default=4)
    ns = parser.parse_args()
    files = episode_files(ns.run / "replay")
    for span in np.array_split(np.arange(len(files)), ns.bins):
        rows = [phase_motion(ep) for i in span if (ep := read_episode_file(files[i][1]))]
        mean = {k: round(float(np.nanmean([r[k] for r in rows])), 2) for k in rows[0]}
        print(json.dumps({"episodes": [int(span[0]), int(span[-1])], **mean}))
    prefill = yaml.safe_load((ns.run / "config.yaml").read_text())["prefill"]
    paths, displacements, done = [], [], 0
    for _, path in files:
        ep = read_episode_file(path)
        if ep is None or done >= prefill:
            break
        done += len(ep["action"]) - 1
        tail = ep["state"][len(ep["state"]) // 2 :]
        paths.append(np.linalg.norm(np.diff(tail, axis=0), axis=1).sum())
        displacements.append(np.linalg.norm(tail[-1] - tail[0]))
    reference = {"random_actions_displacement": float(np.mean(displacements))}
    reference["random_actions_path"] = float(np.mean(paths))
    print(
        json.dumps(
            {"prefill_episodes": len(paths)} | {k: round(v, 2) for k, v in reference.items()}
        )
    )


if __name__ == "__main__":
    main()

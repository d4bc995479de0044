"""What the learned temporal distance D says on real replay sequences, from a run's checkpoint.

    python benchmarks/distance_probe.py RUN_DIR [--seed 0] [--gaps 0 5 15 30 49]

Samples one 16 x 50 replay batch, filters it with the world model, and scores D x horizon (the
achiever's distance in env steps) exactly as the achiever's reward does: from the embed head of
the posterior at step t to the encoder embedding of the observation at step t + gap of the same
sequence, for each gap; and between states of different sequences. A useful D grows with the
gap and is largest across sequences; `gap_0_embed_head_both` scores each state against its own
embed-head output (D's zero as trained). Prints one JSON line. Reads the run directory only.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from peg.report.figures import replay_sample
from peg.run.evaluate import load_run
from peg.run.trainer import to_batch


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("run", type=Path)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--gaps", type=int, nargs="+", default=[0, 5, 15, 30, 49])
    ns = parser.parse_args()
    cfg, agent, state = load_run(ns.run)
    torch.manual_seed(ns.seed)
    sample = replay_sample(ns.run / "replay", cfg.replay_capacity, ns.seed)
    batch = to_batch(sample, agent.wm.spec.kind, agent.device)
    wm, distance = agent.wm, agent.achiever.distance
    with torch.no_grad(), agent.autocast():
        embed = wm.encode(batch["obs"])
        start = wm.rssm.initial(embed.shape[0], agent.device)
        post, _ = wm.rssm.observe(embed, batch["action"], batch["is_first"], start)
        current = wm.embed_head(post.feat())
        length = embed.shape[1]
        row: dict[str, object] = {"env_steps": int(state["counters"]["env_steps"])}
        for gap in ns.gaps:
            if gap < length:
                steps = distance.steps(current[:, : length - gap], embed[:, gap:])
                row[f"gap_{gap}"] = round(steps.float().mean().item(), 2)
        # Gap 0 with the embed head on both sides (how D was trained): separates D's own zero
        # from the embed head's error against the encoder.
        row["gap_0_embed_head_both"] = round(
            distance.steps(current, current).float().mean().item(), 2
        )
        shifted = torch.roll(embed, shifts=1, dims=0)  # the same step of another sequence
        row["other_sequence"] = round(distance.steps(current, shifted).float().mean().item(), 2)
    print(json.dumps(row))


if __name__ == "__main__":
    main()

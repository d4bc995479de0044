"""What the explorer's objective rewards, from a run's latest checkpoint.

    python benchmarks/explorer_probe.py RUN_DIR [--seed 0] [--precision fp32]

Imagines 15-step rollouts (the behaviour horizon) from the posterior states of one 16 x 50
replay batch with four action rules (the explorer's policy sampled and its mode, uniform random
actions, zero actions) and prints, per rule, the mean intrinsic reward per step (ensemble
disagreement) and the decoded positions' net displacement and path length. A policy that
barely beats random or standing still means the objective is flat. Then one line on the world
model on the same batch: the decoder's position error from the posterior and from the one-step
prior, the KL per stochastic dimension (how many dimensions carry information), and the mean
disagreement on those dimensions against the rest. Reads the run directory only.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from peg.agent import Agent
from peg.models.rssm import State, kl_normal
from peg.report.figures import replay_sample
from peg.run.evaluate import load_run
from peg.run.trainer import to_batch


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("run", type=Path)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--precision", choices=("auto", "fp32", "bf16"), default=None)
    ns = parser.parse_args()
    cfg, agent, _ = load_run(ns.run, ns.precision)
    torch.manual_seed(ns.seed)
    sample = replay_sample(ns.run / "replay", cfg.replay_capacity, ns.seed)
    batch = to_batch(sample, agent.wm.spec.kind, agent.device)
    explorer, rssm = agent.explorer, agent.wm.rssm
    action_dim = agent.spec.action_dim

    def uniform(feat: torch.Tensor) -> torch.Tensor:
        return torch.rand(feat.shape[0], action_dim, device=feat.device) * 2 - 1

    rules = {
        "policy sample": lambda f: explorer.ac.act(f, None, True),
        "policy mode": lambda f: explorer.ac.act(f, None, False),
        "uniform random": uniform,
        "zero action": lambda f: torch.zeros(f.shape[0], action_dim, device=f.device),
    }
    with torch.no_grad(), agent.autocast():
        _, post, _ = agent.wm.loss(batch)
        start = post.map(lambda x: x.reshape(-1, x.shape[-1]))
        for name, rule in rules.items():
            states, actions = rssm.imagine(start, rule, cfg.behavior.horizon)
            reward = explorer.reward(states, actions).float()
            pos = agent.wm.decoder(states.feat()).float()[..., :2]
            row = {
                "actions": name,
                "intrinsic_reward_per_step": round(reward.mean().item(), 5),
                "displacement": round((pos[-1] - pos[0]).norm(dim=-1).mean().item(), 2),
                "path": round((pos[1:] - pos[:-1]).norm(dim=-1).sum(0).mean().item(), 2),
            }
            print(json.dumps(row))
        print(json.dumps(world_model_row(agent, batch)))


def world_model_row(agent: Agent, batch: dict[str, torch.Tensor]) -> dict[str, object]:
    """Position precision of the latent and where the ensemble's disagreement lives."""
    wm = agent.wm
    embed = wm.encode(batch["obs"])
    start = wm.rssm.initial(batch["obs"].shape[0], agent.device)
    post, prior = wm.rssm.observe(embed, batch["action"], batch["is_first"], start)
    kl = kl_normal(
        post.mean.unsqueeze(-1),
        post.std.unsqueeze(-1),
        prior.mean.unsqueeze(-1),
        prior.std.unsqueeze(-1),
    )  # per dimension: sum over a trailing axis of 1
    kl_per_dim = kl.reshape(-1, kl.shape[-1]).mean(0).float()
    informative = kl_per_dim > 0.1
    target = batch["obs"].float()[..., :2]

    def position_error(states: State) -> torch.Tensor:
        return (wm.decoder(states.feat()).float()[..., :2] - target).norm(dim=-1)

    feat = post.feat()
    inputs = torch.cat([feat[:, :-1], batch["action"][:, 1:]], -1)
    preds = agent.explorer.disagreement.heads(inputs.reshape(-1, inputs.shape[-1])).float()
    spread = preds.std(0).mean(0)
    post_err, prior_err = position_error(post), position_error(prior)
    return {
        "world_model": "posterior and one-step prior on the batch",
        "position_error_posterior_mean": round(post_err.mean().item(), 3),
        "position_error_posterior_median": round(post_err.median().item(), 3),
        "position_error_prior_mean": round(prior_err.mean().item(), 3),
        "kl_total": round(kl_per_dim.sum().item(), 3),
        "kl_per_dim_sorted": [round(v, 3) for v in kl_per_dim.sort(descending=True)[0].tolist()],
        "informative_dims (kl > 0.1)": int(informative.sum()),
        "disagreement_informative_dims": round(spread[informative].mean().item(), 4),
        "disagreement_other_dims": round(spread[~informative].mean().item(), 4),
    }


if __name__ == "__main__":
    main()

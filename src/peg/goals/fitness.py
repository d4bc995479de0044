"""PEG's goal fitness: the explorer's expected value along the achiever's imagined path."""

from __future__ import annotations

import torch

from peg.agent import Agent
from peg.behavior.actor_critic import lambda_returns
from peg.models.rssm import State


@torch.no_grad()
def achiever_rollout(
    agent: Agent, start: State, goal_embed: torch.Tensor, horizon: int
) -> tuple[State, torch.Tensor]:
    """The achiever imagined going to each of N goal embeddings for `horizon` steps from one
    start latent (batch 1), sampling its actions: states (H+1, N) and actions (H, N, A)."""
    n = goal_embed.shape[0]
    start = start.map(lambda x: x.expand(n, *x.shape[1:]))
    with agent.autocast():
        return agent.wm.rssm.imagine(
            start, lambda feat: agent.achiever.ac.act(feat, goal_embed, sample=True), horizon
        )


@torch.no_grad()
def rollout_fitness(
    agent: Agent, states: State, actions: torch.Tensor, last_returns: int = 0
) -> torch.Tensor:
    """Fitness (N,) of imagined rollouts (states (H+1, N), actions (H, N, A)): the sum of the
    lambda-returns R_0..R_{H-1} of the explorer's intrinsic reward along them, each state's own
    (the explorer's training convention, `Explorer.reward`), bootstrapped with the explorer's
    slow critic (only the last `last_returns` of them when > 0): the original's
    `planner_intr_reward` summed over time."""
    cfg = agent.cfg.behavior
    with agent.autocast():
        rewards = agent.explorer.reward(states, actions)
        values = agent.explorer.ac.value(states.feat(), None, slow=True)
    returns = lambda_returns(rewards.float(), values.float(), cfg.discount, cfg.lam)
    if last_returns > 0:
        returns = returns[-last_returns:]
    return returns.sum(0)


def peg_fitness(
    agent: Agent, start: State, goal_embed: torch.Tensor, horizon: int, last_returns: int = 0
) -> torch.Tensor:
    """Fitness (N,) of N goal embeddings from one start latent (batch 1): `rollout_fitness` of
    the achiever's `achiever_rollout` to each."""
    states, actions = achiever_rollout(agent, start, goal_embed, horizon)
    return rollout_fitness(agent, states, actions, last_returns)

"""Pixel PEG's goal picker (paper section 4.1.1): replay states scored by the PEG fitness."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from peg.config import PlannerConfig, ReplaySearchConfig
from peg.goals.base import Goal, GoalPicker, PickContext
from peg.goals.candidates import goal_embeddings, replay_candidates
from peg.goals.fitness import peg_fitness

CHUNK = 500
"""Candidates imagined at once (bounds the memory of the imagined rollouts)."""


class ReplaySearchPicker(GoalPicker):
    """Scores replay states by their PEG fitness from the current latent; the best is the goal.

    With ``top_k > 0`` the goal is sampled among the k best with probability proportional to
    fitness - min(0, lowest of them) + 1e-6: plain proportional sampling when the fitness is
    positive (as the pixel-PEG fork), shifted up otherwise.
    """

    name = "replay-search"

    def __init__(self, cfg: Any, env: Any) -> None:
        super().__init__(cfg, env)
        self.search: ReplaySearchConfig = cfg.replay_search
        self.planner: PlannerConfig = cfg.planner

    def fitness(
        self, ctx: PickContext, goals: np.ndarray, frames: np.ndarray | None = None
    ) -> np.ndarray:
        """PEG fitness (N,) of goal-space vectors (N, G), embedded from their stored `frames`
        when given (pixel envs), imagined in chunks of `CHUNK`."""
        p = self.planner
        scores = []
        for i in range(0, len(goals), CHUNK):
            part = None if frames is None else frames[i : i + CHUNK]
            embed = goal_embeddings(ctx, goals[i : i + CHUNK], part)
            scores.append(peg_fitness(ctx.agent, ctx.latent, embed, p.horizon, p.last_returns))
        return torch.cat(scores).cpu().numpy().astype(np.float64)

    def pick(self, ctx: PickContext) -> np.ndarray | Goal:
        if ctx.replay.num_episodes == 0:
            return self.clip(ctx.env.state_to_goal(ctx.state))
        goals, frames = replay_candidates(ctx, self.search.candidates)
        fitness = self.fitness(ctx, goals, frames)
        if self.search.top_k <= 0:
            best = int(np.argmax(fitness))
        else:
            top = np.argsort(fitness)[-self.search.top_k :]
            weights = fitness[top] - min(0.0, fitness[top].min()) + 1e-6
            best = int(ctx.rng.choice(top, p=weights / weights.sum()))
        return self.replay_step_goal(goals, frames, best)

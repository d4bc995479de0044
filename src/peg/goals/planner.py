"""The PEG goal picker: CEM or MPPI over the goal space with the PEG fitness."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from peg.config import PlannerConfig
from peg.goals.base import GoalPicker, PickContext
from peg.goals.fitness import peg_fitness


def optimize(
    fitness: Callable[[np.ndarray], np.ndarray],
    mean: np.ndarray,
    std: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    cfg: PlannerConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Refit a diagonal Gaussian to maximise `fitness` (candidates (N, D) -> scores (N,)).

    CEM refits to the top `elite_fraction` (std = sqrt(var + 1e-6)); MPPI to softmax(gamma *
    fitness) weights (std = sqrt(weighted var), no floor), as the original. Candidates are
    clipped to [low, high]. Returns the final (mean, std) and the best candidate seen.
    """
    mean, std = np.asarray(mean, np.float64), np.asarray(std, np.float64)
    best, best_score = mean, -np.inf
    for _ in range(cfg.iterations):
        cand = np.clip(mean + std * rng.standard_normal((cfg.samples, mean.shape[0])), low, high)
        score = np.asarray(fitness(cand.astype(np.float32)), np.float64)
        top = int(np.argmax(score))
        if score[top] > best_score:
            best, best_score = cand[top], score[top]
        if cfg.kind == "cem":
            elites = cand[np.argsort(score)[-max(1, int(cfg.elite_fraction * cfg.samples)) :]]
            mean = elites.mean(0)
            std = np.sqrt(elites.var(0) + 1e-6)
        else:
            w = np.exp(cfg.mppi_gamma * (score - score.max()))
            w /= w.sum()
            mean = (w[:, None] * cand).sum(0)
            std = np.sqrt((w[:, None] * (cand - mean) ** 2).sum(0))
    return mean, std, best


class PEGPicker(GoalPicker):
    """Searches goals every `research_every` episodes and samples the stored Gaussian between."""

    name = "peg"

    def __init__(self, cfg: Any, env: Any) -> None:
        super().__init__(cfg, env)
        self.planner: PlannerConfig = cfg.planner
        self.mean: np.ndarray | None = None
        self.std: np.ndarray | None = None
        self.picks = 0
        box = self.planner.search_low, self.planner.search_high
        self.search_low = self.low if box[0] is None else np.asarray(box[0], np.float32)
        self.search_high = self.high if box[1] is None else np.asarray(box[1], np.float32)

    def search(self, ctx: PickContext) -> None:
        p = self.planner
        mean = np.asarray(p.init_mean if p.init_mean is not None else ctx.state, np.float64)
        std = np.full_like(mean, p.init_std)
        agent = ctx.agent

        def fitness(goals: np.ndarray) -> np.ndarray:
            goal_obs = np.stack([ctx.env.goal_observation(g) for g in goals])
            embed = agent.encode_goal(goal_obs)
            return peg_fitness(agent, ctx.latent, embed, p.horizon, p.last_returns).cpu().numpy()

        self.mean, self.std, _ = optimize(
            fitness, mean, std, self.search_low, self.search_high, p, ctx.rng
        )

    def pick(self, ctx: PickContext) -> np.ndarray:
        if self.mean is None or self.picks % self.planner.research_every == 0:
            self.search(ctx)
        self.picks += 1
        return self.clip(self.mean + self.std * ctx.rng.standard_normal(self.mean.shape))

    def state_dict(self) -> dict[str, Any]:
        return {"mean": self.mean, "std": self.std, "picks": self.picks}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.mean, self.std, self.picks = state["mean"], state["std"], state["picks"]

"""Density-based pickers: MEGA (least dense achieved goal) and Skew-Fit (inverse-density sampling).

Both fit a Gaussian KDE on z-scored goal-space vectors of replay states, refitted every
`refit_every` picks, and score each pick's candidates, also drawn from replay.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.neighbors import KernelDensity

from peg.config import DensityConfig
from peg.goals.base import GoalPicker, PickContext
from peg.goals.candidates import replay_goals


class DensityPicker(GoalPicker):
    """Shared base: subclasses choose among candidates from their log densities.

    The checkpoint holds the pick counter and the fitted-on states (not the KDE itself), so a
    resumed run refits the same KDE and picks the same goals.
    """

    def __init__(self, cfg: Any, env: Any) -> None:
        super().__init__(cfg, env)
        self.density: DensityConfig = cfg.density
        self.picks = 0
        self.fit_goals: np.ndarray | None = None
        self._kde: tuple[KernelDensity, np.ndarray, np.ndarray] | None = None

    def choose(self, log_density: np.ndarray, rng: np.random.Generator) -> int:
        """Index of the chosen candidate."""
        raise NotImplementedError

    def log_density(self, goals: np.ndarray) -> np.ndarray:
        """Log density (N,) of goal-space vectors under the KDE of `fit_goals` (z-scored)."""
        assert self.fit_goals is not None
        if self._kde is None:
            fit = self.fit_goals.astype(np.float64)
            mean, std = fit.mean(0), fit.std(0)
            std = np.where(std > 0, std, 1.0)  # constant dimensions
            d = self.density
            kde = KernelDensity(kernel="gaussian", bandwidth=d.bandwidth, rtol=d.rtol)
            self._kde = (kde.fit((fit - mean) / std), mean, std)
        kde, mean, std = self._kde
        return kde.score_samples((np.asarray(goals, np.float64) - mean) / std)

    def pick(self, ctx: PickContext) -> np.ndarray:
        if ctx.replay.num_episodes == 0:
            goal = ctx.env.state_to_goal(ctx.state)
        else:
            if self.fit_goals is None or self.picks % self.density.refit_every == 0:
                self.fit_goals = replay_goals(ctx, self.density.fit_states)
                self._kde = None
            candidates = replay_goals(ctx, self.density.candidates)
            goal = candidates[self.choose(self.log_density(candidates), ctx.rng)]
        self.picks += 1
        return self.clip(goal)

    def state_dict(self) -> dict[str, Any]:
        return {"picks": self.picks, "fit_goals": self.fit_goals}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.picks, self.fit_goals, self._kde = state["picks"], state["fit_goals"], None


class MegaPicker(DensityPicker):
    """MEGA: the candidate of lowest density."""

    name = "mega"

    def choose(self, log_density: np.ndarray, rng: np.random.Generator) -> int:
        return int(np.argmin(log_density))


class SkewFitPicker(DensityPicker):
    """Skew-Fit: a candidate sampled with probability proportional to its inverse density."""

    name = "skewfit"

    def choose(self, log_density: np.ndarray, rng: np.random.Generator) -> int:
        return int(rng.choice(len(log_density), p=inverse_density_probs(log_density)))


def inverse_density_probs(log_density: np.ndarray) -> np.ndarray:
    """Probabilities proportional to 1 / density, computed in log space (no overflow)."""
    logits = -np.asarray(log_density, np.float64)
    p = np.exp(logits - logits.max())
    return p / p.sum()

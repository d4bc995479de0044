"""CEM and MPPI find the maximum of a known fitness; the PEG picker's schedule."""

from __future__ import annotations

import numpy as np
import pytest

from peg.config import PlannerConfig
from peg.goals.planner import optimize
from peg.goals.registry import make_picker


@pytest.mark.parametrize("kind", ["cem", "mppi"])
def test_planner_finds_known_maximum(kind):
    target = np.array([7.0, 2.0])

    def fitness(x):
        return -((x - target) ** 2).sum(-1)

    cfg = PlannerConfig(kind=kind, samples=500, iterations=5, mppi_gamma=2.0)
    mean, std, best = optimize(
        fitness,
        np.zeros(2),
        np.full(2, 4.0),
        np.full(2, -0.5),
        np.full(2, 9.5),
        cfg,
        np.random.default_rng(0),
    )
    assert np.linalg.norm(mean - target) < 0.3
    assert np.linalg.norm(best - target) < 0.3
    assert (std < 1.0).all()


def test_planner_respects_bounds():
    cfg = PlannerConfig(kind="cem", samples=100, iterations=3)
    seen = []

    def fitness(x):
        seen.append(x)
        return x.sum(-1)  # maximum outside the box, at its corner

    _, _, best = optimize(
        fitness,
        np.zeros(2),
        np.full(2, 4.0),
        np.full(2, -0.5),
        np.full(2, 9.5),
        cfg,
        np.random.default_rng(1),
    )
    allx = np.concatenate(seen)
    assert allx.min() >= -0.5 and allx.max() <= 9.5
    assert best.sum() > 17.0  # close to the corner (9.5, 9.5)


def test_mppi_refit_has_no_std_floor():
    """The original's MPPI std is the weighted standard deviation itself: with all weight on one
    candidate it is exactly 0 (CEM keeps its sqrt(var + 1e-6) floor)."""
    cfg = PlannerConfig(kind="mppi", samples=50, iterations=1, mppi_gamma=1e9)

    def fitness(x):
        return x[:, 0]  # distinct scores: one candidate takes all the weight

    mean, std, best = optimize(
        fitness,
        np.zeros(2),
        np.ones(2),
        np.full(2, -10.0),
        np.full(2, 10.0),
        cfg,
        np.random.default_rng(0),
    )
    np.testing.assert_allclose(mean, best)
    assert (std == 0).all()


def test_peg_search_scores_candidates_in_the_originals_box(debug_cfg, maze, agent, context):
    """Point Maze searches over the original's box [0, 10]^2, not the maze's [-0.5, 9.5]^2: with
    the initial Gaussian at (0, 0), std 4, many candidates are clipped onto 0, none below it."""
    obs, _ = maze.reset(seed=0)
    latent = agent.observe(agent.initial(1), obs["state"][None], np.ones(1, bool))
    scored = []
    goal_observation = maze.goal_observation

    def recording(goal):
        scored.append(np.array(goal))
        return goal_observation(goal)

    maze.goal_observation = recording
    make_picker("peg", debug_cfg, maze).pick(context(None, 0, agent, latent))
    scored = np.stack(scored)
    assert len(scored) == debug_cfg.planner.samples * debug_cfg.planner.iterations
    assert scored.min() == 0.0 and scored.max() <= 10.0
    assert (scored == 0.0).mean() > 0.1


def test_peg_searches_on_the_scheduled_picks_only(debug_cfg, maze, agent, context, monkeypatch):
    """A search (`iterations` fitness evaluations) on picks 0, k, 2k, ... with k =
    `research_every`, none in between, and the schedule continues across a checkpoint."""
    from peg.goals import planner

    evaluations = []
    real = planner.peg_fitness

    def counting(*args, **kwargs):
        evaluations[-1] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(planner, "peg_fitness", counting)
    obs, _ = maze.reset(seed=0)
    latent = agent.observe(agent.initial(1), obs["state"][None], np.ones(1, bool))
    every, iterations = debug_cfg.planner.research_every, debug_cfg.planner.iterations
    assert every == 3

    def picks(picker, first, n):
        goals = []
        for i in range(first, first + n):
            evaluations.append(0)
            goals.append(picker.pick(context(None, i, agent, latent)))
        return goals

    picker = make_picker("peg", debug_cfg, maze)
    goals = picks(picker, 0, 7)
    assert evaluations == [iterations if i % every == 0 else 0 for i in range(7)]
    assert len({g.tobytes() for g in goals}) == 7  # drawn anew from the Gaussian between
    resumed = make_picker("peg", debug_cfg, maze)
    resumed.load_state_dict(picker.state_dict())
    evaluations.clear()
    picks(resumed, 7, 3)
    assert evaluations == [0, 0, iterations]  # picks 7, 8, 9

"""Properties every registered goal picker shares: goals inside the goal bounds, same seed same
goals, another seed other goals; on the real Point Maze with a real (untrained) agent and a
random-action replay."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from peg.goals.base import as_goal
from peg.goals.registry import make_picker, picker_names


@pytest.mark.parametrize("name", picker_names())
def test_goals_in_bounds_and_seeded(
    name, debug_cfg, maze, agent, random_replay, context, in_bounds
):
    obs, _ = maze.reset(seed=0)
    latent = agent.observe(agent.initial(1), obs["state"][None], np.ones(1, bool))
    runs = []
    for _ in range(2):
        torch.manual_seed(0)
        picker = make_picker(name, debug_cfg, maze)
        for episode in random_replay.episodes():
            picker.observe(episode)
        goals = []
        for seed in range(4):
            goal = as_goal(picker.pick(context(random_replay, seed, agent, latent))).vector
            in_bounds(goal, maze)
            goals.append(goal)
        runs.append(np.stack(goals))
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("name", picker_names())
def test_different_seeds_give_different_goals(name, debug_cfg, maze, agent, random_replay, context):
    obs, _ = maze.reset(seed=0)
    latent = agent.observe(agent.initial(1), obs["state"][None], np.ones(1, bool))
    goals = []
    for seed in (0, 1):
        torch.manual_seed(0)
        picker = make_picker(name, debug_cfg, maze)
        for episode in random_replay.episodes():
            picker.observe(episode)
        goals.append(as_goal(picker.pick(context(random_replay, seed, agent, latent))).vector)
    assert not np.array_equal(goals[0], goals[1])

"""Fixtures for goal-picker tests: hand-made and random Point Maze replays, pick contexts."""

from __future__ import annotations

import numpy as np
import pytest

from peg.envs.registry import make_env
from peg.goals.base import PickContext
from peg.replay import Replay
from peg.run.driver import rollout
from peg.run.schedules import EpisodePlan


def hand_episode(states) -> dict[str, np.ndarray]:
    """A replay-format Point Maze episode visiting `states` (L+1, 2)."""
    states = np.asarray(states, np.float32)
    n = len(states)
    return {
        "state": states,
        "action": np.zeros((n, 2), np.float32),
        "is_first": np.arange(n) == 0,
        "success": np.zeros(n, bool),
        "achiever": np.ones(n, bool),
        "goal": np.zeros(2, np.float32),
    }


@pytest.fixture
def episode():
    return hand_episode


@pytest.fixture
def replay_of():
    """Build a replay from hand-made episodes (each a (L+1, 2) array of states)."""

    def make(*episodes) -> Replay:
        replay = Replay(10**6)
        for states in episodes:
            replay.add(hand_episode(states))
        return replay

    return make


@pytest.fixture
def random_replay():
    """Six random-action Point Maze episodes (306 rows)."""
    envs = [make_env("pointmaze") for _ in range(2)]
    replay = Replay(10**6)
    for r in range(3):
        for ep in rollout(
            envs,
            None,
            [EpisodePlan(achiever_first=True, hand_over=True)] * 2,
            lambda i, lat, s: np.zeros(2, np.float32),
            seeds=[2 * r, 2 * r + 1],
            rng=np.random.default_rng(r),
        ):
            replay.add(ep)
    return replay


@pytest.fixture
def context(maze):
    """Build a PickContext on the real Point Maze (agent and latent only where given)."""
    _, info = maze.reset(seed=0)

    def make(replay=None, seed=0, agent=None, latent=None) -> PickContext:
        replay = Replay(10**6) if replay is None else replay
        rng = np.random.default_rng(seed)
        return PickContext(agent, maze, replay, latent, info["state"], rng)

    return make


def assert_in_bounds(goal: np.ndarray, env) -> None:
    assert goal.dtype == np.float32 and goal.shape == env.goal_low.shape
    assert (goal >= env.goal_low).all() and (goal <= env.goal_high).all()


@pytest.fixture
def in_bounds():
    return assert_in_bounds

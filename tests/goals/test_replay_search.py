"""Replay search (pixel PEG): the best of a known fitness, top-k sampling, the real fitness."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import peg.goals.replay_search as replay_search
from peg.config import validate
from peg.envs.registry import make_env
from peg.errors import ConfigError
from peg.goals.base import Goal, PickContext
from peg.goals.registry import make_picker
from peg.goals.replay_search import ReplaySearchPicker
from peg.replay import Replay
from peg.run.driver import rollout
from peg.run.schedules import EpisodePlan


class IdentityEncoder:
    """Stands in for the agent: the goal embedding is the goal itself."""

    def encode_goal(self, goal_obs):
        return torch.as_tensor(np.asarray(goal_obs, np.float32))


@pytest.fixture
def known_fitness(monkeypatch):
    """Replace the PEG fitness by fn(embeddings (N, 2)) -> (N,); records the calls."""
    calls = []

    def install(fn):
        def fake(agent, latent, embed, horizon, last_returns):
            calls.append((len(embed), horizon, last_returns))
            return torch.as_tensor(fn(embed.numpy().astype(np.float64)))

        monkeypatch.setattr(replay_search, "peg_fitness", fake)
        return calls

    return install


def make(debug_cfg, maze, **search):
    for key, value in search.items():
        setattr(debug_cfg.replay_search, key, value)
    return ReplaySearchPicker(debug_cfg, maze)


def test_picks_the_maximum_of_a_known_fitness(debug_cfg, maze, replay_of, context, known_fitness):
    target = np.array([6.3, 2.7])
    calls = known_fitness(lambda e: -((e - target) ** 2).sum(1))
    rng = np.random.default_rng(0)
    episodes = [rng.uniform(-0.5, 9.5, (51, 2)).astype(np.float32) for _ in range(25)]
    states = np.concatenate(episodes)
    picker = make(debug_cfg, maze, candidates=5000)  # more than the 1275 rows: every row once
    goal = picker.pick(context(replay_of(*episodes), agent=IdentityEncoder()))
    np.testing.assert_array_equal(goal, states[np.argmin(((states - target) ** 2).sum(1))])
    p = debug_cfg.planner
    assert calls == [(500, p.horizon, p.last_returns)] * 2 + [(275, p.horizon, p.last_returns)]


@pytest.mark.parametrize(
    ("offset", "probs"),
    [(-4.7, [1 / 6, 2 / 6, 3 / 6]), (-10.0, [0.0, 1 / 3, 2 / 3])],
    ids=["positive", "negative"],
)
def test_top_k_samples_in_proportion_to_shifted_fitness(
    debug_cfg, maze, replay_of, context, known_fitness, offset, probs
):
    # Fitness x + offset of states x = 0.0, 0.1, ..., 5.0: the top 3 are x = 4.8, 4.9, 5.0.
    known_fitness(lambda e: e[:, 0] + offset)
    states = np.stack([np.linspace(0, 5, 51), np.zeros(51)], 1)
    picker = make(debug_cfg, maze, candidates=100, top_k=3)
    ctx = context(replay_of(states), seed=1, agent=IdentityEncoder())
    xs = np.array([picker.pick(ctx)[0] for _ in range(600)])
    top = np.float32([4.8, 4.9, 5.0])
    assert np.isin(xs, top).all()
    freq = [(xs == x).mean() for x in top]
    np.testing.assert_allclose(freq, probs, atol=0.07)


def test_empty_replay_falls_back_to_the_start_state(debug_cfg, maze, context):
    ctx = context()
    np.testing.assert_array_equal(make(debug_cfg, maze).pick(ctx), ctx.state)


def test_real_fitness_gives_replay_states_in_bounds(
    debug_cfg, maze, agent, random_replay, context, in_bounds
):
    picker = make_picker("replay-search", debug_cfg, maze)
    assert isinstance(picker, ReplaySearchPicker)
    obs, _ = maze.reset(seed=0)
    latent = agent.observe(agent.initial(1), obs["state"][None], np.ones(1, bool))
    states = np.concatenate([ep["state"] for ep in random_replay.episodes()])
    goals = []
    for _ in range(2):
        torch.manual_seed(0)
        goal = picker.pick(context(random_replay, seed=3, agent=agent, latent=latent))
        in_bounds(goal, maze)
        assert (states == goal).all(1).any()
        goals.append(goal)
    np.testing.assert_array_equal(goals[0], goals[1])  # same seeds, same goal


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("candidates", 0, "replay_search.candidates must be a positive integer, got 0"),
        ("top_k", -1, "replay_search.top_k must be >= 0, got -1"),
    ],
)
def test_config_rejects_bad_values(debug_cfg, field, value, message):
    setattr(debug_cfg.replay_search, field, value)
    with pytest.raises(ConfigError, match=message):
        validate(debug_cfg)


def test_pixel_goals_are_the_stored_frames_not_renders(debug_cfg, known_fitness, monkeypatch):
    """On a pixel env the picked goal carries the frame stored in replay, scored without any
    rendering, and the driver hands that frame to the env as the goal image."""
    env = make_env("pointmaze-pixel")
    replay = Replay(10**6)
    plans, rng = [EpisodePlan(True, True)], np.random.default_rng(0)
    for ep in rollout([env], None, plans, lambda *_: np.zeros(2, np.float32), [0], rng=rng):
        replay.add(ep)
    stored = next(replay.episodes())
    # The fitness prefers the row whose frame has the largest pixel sum.
    known_fitness(lambda e: e.reshape(len(e), -1).sum(1))

    def no_render(goal):
        raise AssertionError("replay search rendered a goal image")

    _, info = env.reset(seed=0)
    monkeypatch.setattr(env, "goal_observation", no_render)
    picker = make(debug_cfg, env, candidates=5000)  # more than the 51 rows: every row once
    ctx = PickContext(IdentityEncoder(), env, replay, None, info["state"], np.random.default_rng(0))
    goal = picker.pick(ctx)
    assert isinstance(goal, Goal)
    best = int(np.argmax(stored["image"].reshape(len(stored["image"]), -1).sum(1)))
    np.testing.assert_array_equal(goal.observation, stored["image"][best])
    np.testing.assert_array_equal(goal.vector, stored["state"][best])

    obs, _ = env.set_goal(goal.vector, goal.observation)
    np.testing.assert_array_equal(obs["goal"], stored["image"][best])
    with pytest.raises(ValueError, match="goal observation must have shape"):
        env.set_goal(goal.vector, goal.observation[:32])

"""Evaluation: each episode's goal is the env's `eval_goal`, drawn from the evaluation's RNG."""

from __future__ import annotations

import numpy as np
import torch

from peg.agent import Agent, obs_spec
from peg.config import base_config
from peg.envs.pointmaze import EVAL_GOALS, PointMazeCore, cell_of
from peg.envs.registry import make_env
from peg.run import evaluate


def recorded_evaluation(monkeypatch, envs, agent, episodes: int, seed: int):
    """`evaluate.evaluate` on `envs` with `episodes` per goal; returns (result, episodes, the
    goal observation `set_goal` gave for each goal vector, by its bytes)."""
    recorded: list[dict[str, np.ndarray]] = []
    goal_obs: dict[bytes, np.ndarray] = {}

    def recording(*args, **kwargs):
        episodes = goal_episodes(*args, **kwargs)
        recorded.extend(episodes)
        return episodes

    def watch(env):
        set_goal = env.set_goal

        def watched(goal, observation=None):
            obs, info = set_goal(goal, observation)
            goal_obs[np.asarray(goal, np.float32).tobytes()] = obs["goal"]
            return obs, info

        monkeypatch.setattr(env, "set_goal", watched)

    goal_episodes = evaluate.goal_episodes
    monkeypatch.setattr(evaluate, "goal_episodes", recording)
    for env in envs:
        watch(env)
    result = evaluate.evaluate(envs, agent, episodes, np.random.default_rng(seed))
    monkeypatch.undo()
    return result, recorded, goal_obs


def test_episodes_run_on_sampled_goals_reproducible_per_seed(monkeypatch, agent):
    envs = [make_env("pointmaze") for _ in range(len(EVAL_GOALS))]
    result, episodes, goal_obs = recorded_evaluation(monkeypatch, envs, agent, 2, seed=5)
    assert result["goals"] == EVAL_GOALS.tolist()
    goals = np.array([ep["goal"] for ep in episodes])
    jobs = np.repeat(np.arange(len(EVAL_GOALS)), 2)
    assert (cell_of(goals) == EVAL_GOALS[jobs]).all()
    assert not (goals == EVAL_GOALS[jobs]).all(axis=1).any()  # never the cell centre
    assert not (goals[0::2] == goals[1::2]).all(axis=1).any()  # a new goal every episode
    given = np.array([goal_obs[g.tobytes()] for g in goals])
    np.testing.assert_array_equal(given, goals)  # the goal the agent saw
    # The same seed gives the same goals, another seed other goals.
    _, again, _ = recorded_evaluation(monkeypatch, envs, agent, 2, seed=5)
    np.testing.assert_array_equal(np.array([ep["goal"] for ep in again]), goals)
    _, other, _ = recorded_evaluation(monkeypatch, envs, agent, 2, seed=6)
    assert not (np.array([ep["goal"] for ep in other]) == goals).all(axis=1).any()


def test_pixel_goal_image_is_rendered_at_the_sampled_goal(monkeypatch):
    cfg = base_config("pointmaze-pixel", ("debug",))
    envs = [make_env("pointmaze-pixel") for _ in range(len(EVAL_GOALS))]
    torch.manual_seed(0)
    agent = Agent(obs_spec(envs[0]), cfg, torch.device("cpu"), "fp32")
    _, episodes, goal_obs = recorded_evaluation(monkeypatch, envs, agent, 1, seed=0)
    goals = np.array([ep["goal"] for ep in episodes])
    assert not (goals == EVAL_GOALS).all(axis=1).any()
    given = np.array([goal_obs[g.tobytes()] for g in goals])
    np.testing.assert_array_equal(given, PointMazeCore().render(goals))

"""Tests of the dm_control walker goal environment (needs the `mujoco` extra)."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from peg.config import base_config
from peg.envs.registry import env_info, make_env
from peg.envs.walker import STAND_POSE, WalkerEnv
from peg.errors import GoalError
from peg.run.logger import read_metrics


@pytest.fixture(scope="module")
def walker() -> WalkerEnv:
    return make_env("walker", render_mode="rgb_array")


def test_gymnasium_env_checker_passes(walker: WalkerEnv) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(walker, skip_render_check=False)


def test_goals_and_bounds(walker: WalkerEnv) -> None:
    goals = walker.eval_goals()
    assert goals.shape == (4, 9) and goals.dtype == np.float32
    assert len(goals) == env_info("walker").num_eval_goals
    np.testing.assert_array_equal(goals[:, 1], [-12, -6, 6, 12])
    others = np.delete(goals, 1, axis=1)
    np.testing.assert_array_equal(others, np.tile(np.delete(STAND_POSE, 1), (4, 1)))
    assert walker.goal_low.shape == walker.goal_high.shape == (9,)
    assert ((goals >= walker.goal_low) & (goals <= walker.goal_high)).all()
    space = walker.observation_space["state"]
    assert (space.low <= walker.goal_low).all() and (space.high >= walker.goal_high).all()
    np.testing.assert_allclose(walker.goal_high[[4, 7]], 0.0)  # knees bend one way
    assert walker.action_space.shape == (6,) and walker.episode_length == 150


def test_success_on_the_goal_not_at_the_start(walker: WalkerEnv) -> None:
    for g, goal in enumerate(walker.eval_goals()):
        obs, info = walker.reset(seed=g, options={"goal": goal})
        np.testing.assert_array_equal(obs["goal"], goal)
        assert not info["success"]
        assert walker.success(goal, goal)
        moved = info["state"].copy()
        moved[1] = goal[1] + 0.09
        assert walker.success(moved, goal)  # only x is judged
        moved[1] = goal[1] + 0.11
        assert not walker.success(moved, goal)


def test_episode_steps_and_set_goal(walker: WalkerEnv) -> None:
    obs, info = walker.reset(seed=3)
    np.testing.assert_array_equal(obs["state"], info["state"])
    assert abs(info["state"][1]) < 1e-6 and info["state"][0] == 0.0  # dropped from x = 0
    goal = walker.eval_goals()[2]
    obs2, _ = walker.set_goal(goal)
    np.testing.assert_array_equal(obs2["state"], obs["state"])
    np.testing.assert_array_equal(obs2["goal"], goal)
    with pytest.raises(GoalError, match=r"outside the goal bounds in dimension 0: 100.0 not in"):
        walker.set_goal(np.full(9, 100.0, np.float32))
    edge, _ = walker.set_goal(walker.goal_high)  # the bounds themselves are goals
    np.testing.assert_array_equal(edge["goal"], walker.goal_high)
    with pytest.raises(ValueError, match=r"goal must be a finite vector of shape \(9,\)"):
        walker.set_goal(np.zeros(3))
    walker.action_space.seed(0)
    space = walker.observation_space["state"]
    for t in range(1, 151):
        obs, reward, terminated, truncated, info = walker.step(walker.action_space.sample())
        assert not terminated and truncated == (t == 150)
        assert space.contains(obs["state"]) and reward == float(info["success"])
    assert obs["state"][0] < -0.5  # fell from the drop height


def test_render_a_64px_frame(walker: WalkerEnv) -> None:
    walker.reset(seed=0)
    frame = walker.render()
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # not a blank image
    assert make_env("walker").render() is None


def test_env_preset_and_debug_budget() -> None:
    cfg = base_config("walker", ())
    assert cfg.planner.kind == "mppi" and cfg.planner.init_mean is None
    assert (cfg.planner.samples, cfg.planner.horizon, cfg.planner.last_returns) == (500, 75, 10)
    assert (cfg.go_explore.goal_steps, cfg.go_explore.subgoal_threshold) == (75, 2.0)
    assert (cfg.recent_window, cfg.eval_every, cfg.eval_episodes) == (666, 66, 10)
    debug = base_config("walker", ("debug",))
    assert (debug.planner.horizon, debug.eval_episodes) == (5, 1)


@pytest.mark.slow
def test_debug_training_run_through_the_cli(tmp_path) -> None:
    logdir = tmp_path / "walker"
    args = ["train", "--env", "walker", "--preset", "debug", "--steps", "300"]
    out = subprocess.run(
        [sys.executable, "-m", "peg.cli", *args, "--logdir", str(logdir), "--no-progress"],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    assert out.returncode == 0, out.stderr
    metrics = read_metrics(logdir / "metrics.jsonl")
    train = [m for m in metrics if "train/wm/loss" in m]
    assert train and all(np.isfinite(float(m["train/wm/loss"])) for m in train)
    evals = [m for m in metrics if "eval/success_mean" in m]
    assert evals and all(f"eval/success/goal_{g}" in evals[-1] for g in range(4))

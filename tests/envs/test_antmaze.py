"""Tests of the Ant Maze goal environment (needs the `mujoco` extra)."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from peg.config import base_config
from peg.envs.antmaze import LOCATIONS, MAZE, AntMazeEnv, standing_pose
from peg.envs.registry import env_info, make_env
from peg.run.logger import read_metrics


@pytest.fixture(scope="module")
def ant() -> AntMazeEnv:
    return make_env("antmaze", render_mode="rgb_array")


def test_gymnasium_env_checker_passes(ant: AntMazeEnv) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(ant, skip_render_check=False)


def test_goals_and_bounds(ant: AntMazeEnv) -> None:
    goals = ant.eval_goals()
    assert goals.shape == (32, 29) and goals.dtype == np.float32
    assert len(goals) == env_info("antmaze").num_eval_goals
    np.testing.assert_allclose(goals[::4, :2], LOCATIONS)
    np.testing.assert_array_equal(goals[:, 15:], 0.0)  # zero velocity
    np.testing.assert_allclose(np.linalg.norm(goals[:, 3:7], axis=1), 1.0, rtol=1e-6)
    yaw = 2 * np.arctan2(goals[:4, 6], goals[:4, 3])
    np.testing.assert_allclose(np.rad2deg(yaw), [0, 90, 180, 270], atol=1e-4)
    assert ((goals >= ant.goal_low) & (goals <= ant.goal_high)).all()
    # Every goal location is a free cell of the maze (cell centres at 2 * (col - 1), 2 * (row - 1)).
    for x, y in LOCATIONS:
        assert MAZE[round(y / 2) + 1][round(x / 2) + 1] != "1"
    assert ant.action_space.shape == (8,) and ant.episode_length == 500


def test_success_on_the_goal_not_at_the_start(ant: AntMazeEnv) -> None:
    for g, goal in enumerate(ant.eval_goals()):
        obs, info = ant.reset(seed=g, options={"goal": goal})
        np.testing.assert_array_equal(obs["goal"], goal)
        assert ant.success(goal, goal)
        assert info["success"] == (g < 4)  # only the (0, 0.2) goals are reached at the start
    far = standing_pose(0, 0.2, 0)
    far[:2] += (0.6, 0.7)  # 0.92 m away
    assert ant.success(far, standing_pose(0, 0.2, 0))
    far[:2] += 0.1
    assert not ant.success(far, standing_pose(0, 0.2, 0))


def test_walls_block_the_ant(ant: AntMazeEnv) -> None:
    """Pushed toward the wall at y = 2 (cell (0, 2) is a wall), the torso stays below it."""
    ant.reset(seed=0)
    ant.data.qvel[1] = 3.0
    for _ in range(40):
        obs, *_ = ant.step(np.zeros(8))
    assert obs["state"][1] < 1.0


def test_episode_steps_and_render(ant: AntMazeEnv) -> None:
    obs, info = ant.reset(seed=1)
    np.testing.assert_array_equal(obs["state"], info["state"])
    assert np.abs(info["state"][:2]).max() <= 0.1
    ant.action_space.seed(0)
    for t in range(1, 501):
        obs, reward, terminated, truncated, info = ant.step(ant.action_space.sample())
        assert not terminated and truncated == (t == 500)
        assert reward == float(info["success"])
    assert ant.observation_space["state"].contains(obs["state"])
    frame = ant.render()
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8 and frame.std() > 5


def test_env_preset() -> None:
    cfg = base_config("antmaze", ())
    np.testing.assert_array_equal(np.float32(cfg.planner.init_mean), standing_pose(0, 0, 0))
    assert (cfg.planner.kind, cfg.planner.samples, cfg.planner.horizon) == ("mppi", 500, 150)
    assert (cfg.planner.init_std, cfg.behavior.discount) == (10.0, 0.996)
    assert (cfg.go_explore.goal_steps, cfg.go_explore.subgoal_threshold) == (150, 2.0)
    assert (cfg.recent_window, cfg.eval_every, cfg.eval_episodes) == (200, 40, 10)
    debug = base_config("antmaze", ("debug",))
    assert (debug.planner.horizon, debug.eval_episodes) == (5, 1)


# The real CLI with episodes cut to 25 steps: the final evaluation (32 goals) of 500-step
# episodes alone would take about a minute on two shared cores.
SHORT_RUN = """
import sys
import peg.envs.antmaze as antmaze
antmaze.EPISODE_LENGTH = 25
from peg.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.slow
def test_debug_training_run_through_the_cli(tmp_path) -> None:
    logdir = tmp_path / "ant"
    args = ["train", "--env", "antmaze", "--preset", "debug", "--steps", "200", "--no-progress"]
    out = subprocess.run(
        [sys.executable, "-c", SHORT_RUN, *args, "--logdir", str(logdir)],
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
    assert evals and f"eval/success/goal_{31}" in evals[-1]

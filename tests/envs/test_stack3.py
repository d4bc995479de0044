"""Tests of the 3-Block Stack goal environments ``stack3`` and ``stack3-pixel`` (`mujoco` extra)."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from peg.config import base_config
from peg.envs import stack3_goals
from peg.envs.registry import env_info, make_env
from peg.envs.stack3 import (
    ACTION_SCALE,
    BLOCK_HALF,
    SUCCESS_DISTANCE,
    Stack3Env,
    denormalize,
    normalize,
    start_state,
)
from peg.envs.stack3_goals import GOAL_GROUPS, PICK_POINT
from peg.errors import GoalError
from peg.run.logger import read_metrics

NAMES = ("stack3", "stack3-pixel")


@pytest.fixture(scope="module")
def env() -> Stack3Env:
    return make_env("stack3")


@pytest.fixture(scope="module")
def pixel_env() -> Stack3Env:
    return make_env("stack3-pixel")


@pytest.mark.parametrize("name", NAMES)
def test_gymnasium_env_checker_passes(name: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(make_env(name, render_mode="rgb_array"), skip_render_check=False)


def test_goals_and_bounds(env: Stack3Env) -> None:
    goals = env.eval_goals()
    assert goals.shape == (15, 14) and goals.dtype == np.float32
    assert len(goals) == env_info("stack3").num_eval_goals == 15
    assert env_info("stack3-pixel").num_eval_goals == 15
    assert ((goals >= env.goal_low) & (goals <= env.goal_high)).all()
    assert env.observation_space["state"].contains(goals[0])
    assert {k: list(v) for k, v in env.goal_groups().items()} == {
        "pick": [0, 1, 2],
        "towers2": list(range(3, 9)),
        "towers3": list(range(9, 15)),
    }
    raw = denormalize(goals)
    blocks = raw[:, 5:].reshape(15, 3, 3)
    np.testing.assert_allclose(blocks[:, :, 0], 1.33, atol=1e-3)  # all in the slab's middle
    for g in GOAL_GROUPS["pick"]:
        np.testing.assert_allclose(raw[g, :3], PICK_POINT, atol=2e-3)
        np.testing.assert_allclose(blocks[g, g], PICK_POINT, atol=2e-3)  # held at the gripper
    for group, height in (("towers2", 2), ("towers3", 3)):
        for g in GOAL_GROUPS[group]:
            z = np.sort(blocks[g, :, 2])[::-1][:height]  # the tower's cubes, top first
            np.testing.assert_allclose(-np.diff(z), 2 * BLOCK_HALF, atol=2e-3)
            top = np.argmax(blocks[g, :, 2])
            np.testing.assert_allclose(raw[g, :2], blocks[g, top, :2], atol=1e-3)
    # Every goal distinct: no two share all judged positions.
    assert len({tuple(np.round(r, 2)) for r in raw}) == 15
    assert env.action_space.shape == (4,) and env.episode_length == 150


def test_goals_are_rebuilt_identically(env: Stack3Env) -> None:
    """The goals are simulated on first use, not stored: a rebuild gives the same numbers."""
    first = env.eval_goals()
    stack3_goals._goals.cache_clear()
    np.testing.assert_array_equal(stack3_goals.eval_goals(), first)
    first[0] = 0  # a copy: the cache is not changed
    assert (env.eval_goals()[0] != 0).any()


def test_normalisation_round_trip() -> None:
    raw = start_state()
    np.testing.assert_allclose(denormalize(normalize(raw)), raw, atol=1e-6)
    assert (normalize(raw + 10) == 1).all() and (normalize(raw - 10) == 0).all()


def test_success_on_the_goal_not_at_the_start(env: Stack3Env) -> None:
    for g, goal in enumerate(env.eval_goals()):
        obs, info = env.reset(seed=g, options={"goal": goal})
        np.testing.assert_array_equal(obs["goal"], goal)
        assert not info["success"], g
        assert env.success(goal, goal)
    # Judged in metres on the grip point and each cube; the fingers are not judged.
    goal = env.eval_goals()[12]
    for index in (0, 2, 5, 9, 13):
        for shift, expected in ((SUCCESS_DISTANCE - 1e-3, True), (SUCCESS_DISTANCE + 1e-3, False)):
            moved = denormalize(goal)
            moved[index] -= shift
            assert env.success(normalize(moved), goal) == expected, (index, shift)
    fingers = denormalize(goal)
    fingers[3:5] = 0.0
    assert env.success(normalize(fingers), goal)


def test_episode_steps_and_set_goal(env: Stack3Env) -> None:
    obs, info = env.reset(seed=3)
    np.testing.assert_array_equal(obs["state"], info["state"])
    np.testing.assert_allclose(denormalize(info["state"]), start_state(), atol=1e-6)
    goal = env.eval_goals()[4]
    obs2, _ = env.set_goal(goal)
    np.testing.assert_array_equal(obs2["state"], obs["state"])
    with pytest.raises(GoalError, match=r"outside the goal bounds in dimension 0: 5.0 not in"):
        env.set_goal(np.full(14, 5.0, np.float32))
    edge, _ = env.set_goal(env.goal_high)  # the bounds themselves are goals
    np.testing.assert_array_equal(edge["goal"], env.goal_high)
    with pytest.raises(ValueError, match=r"goal must be a finite vector of shape \(14,\)"):
        env.set_goal(np.zeros(3))
    env.action_space.seed(0)
    space = env.observation_space["state"]
    for t in range(1, 151):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert not terminated and truncated == (t == 150)
        assert space.contains(obs["state"]) and reward == float(info["success"])
    # Actions move the grip point by at most 5 cm a step and keep it in the slab.
    env.reset(seed=0)
    before = denormalize(env.state)[:3]
    env.step(np.array([0, 1, -1, 1], np.float32))
    moved = denormalize(env.state)[:3] - before
    assert 0.03 < moved[1] <= ACTION_SCALE + 1e-3 and -ACTION_SCALE - 1e-3 <= moved[2] < -0.03
    for _ in range(10):
        env.step(np.array([1, 1, 1, 1], np.float32))
    np.testing.assert_allclose(denormalize(env.state)[:3], (1.36, 0.86, 0.59), atol=2e-3)


def test_pixel_frames(pixel_env: Stack3Env) -> None:
    goal = pixel_env.eval_goals()[9]
    obs, info = pixel_env.reset(seed=0, options={"goal": goal})
    assert set(obs) == {"image", "goal"}
    for image in obs.values():
        assert image.shape == (64, 64, 3) and image.dtype == np.uint8 and image.std() > 5
    assert pixel_env.observation_space["image"].contains(obs["image"])
    np.testing.assert_array_equal(obs["goal"], pixel_env.goal_observation(goal))
    assert np.abs(obs["goal"].astype(int) - obs["image"]).mean() > 1  # the tower is drawn
    np.testing.assert_allclose(denormalize(info["state"]), start_state(), atol=1e-6)
    before = obs["image"]
    for _ in range(3):
        obs, *_ = pixel_env.step(np.array([0, 0, -1, 1], np.float32))  # the gripper goes down
    assert np.abs(obs["image"].astype(int) - before).sum(-1).astype(bool).sum() > 20
    np.testing.assert_array_equal(obs["image"], pixel_env.render_frame())


# A scripted pick-and-place controller acting only through env.step.
SAFE_Z = 0.59
GRASP_STEPS = 5


class Script:
    """Moves the grip point with proportional actions; counts the env steps used."""

    def __init__(self, env: Stack3Env) -> None:
        self.env, self.info = env, {}

    def raw(self) -> np.ndarray:
        return denormalize(self.env.state)

    def act(self, delta: np.ndarray, grip: float) -> None:
        action = np.append(np.clip(delta / ACTION_SCALE, -1, 1), grip).astype(np.float32)
        *_, truncated, self.info = self.env.step(action)
        assert not truncated, "the script ran out of steps"

    def move(self, target: np.ndarray, grip: float, tol: float = 0.003) -> None:
        for _ in range(40):
            delta = np.asarray(target) - self.raw()[:3]
            if np.abs(delta).max() < tol:
                return
            self.act(delta, grip)
        raise AssertionError(f"the gripper did not reach {target}")

    def hold(self, grip: float, steps: int) -> None:
        for _ in range(steps):
            self.act(np.zeros(3), grip)

    def pick(self, block: int) -> None:
        here = self.raw()
        pos = here[5 + 3 * block : 8 + 3 * block]
        self.move([*here[:2], SAFE_Z], 1)
        self.move([*pos[:2], SAFE_Z], 1)
        self.move(pos, 1)
        self.hold(-1, GRASP_STEPS)
        self.move([*pos[:2], SAFE_Z], -1)

    def place(self, pos: np.ndarray, lift: float) -> None:
        self.move([*pos[:2], SAFE_Z], -1)
        self.move(pos + np.array([0, 0, 0.002]), -1)
        self.hold(1, GRASP_STEPS)
        self.move(pos + np.array([0, 0, lift]), 1)


def test_scripted_pick_and_place_reaches_every_goal(env: Stack3Env) -> None:
    """Every goal is reached through env.step actions, and the towers stand after release."""
    for g, goal in enumerate(env.eval_goals()):
        env.reset(seed=0, options={"goal": goal})
        script, target = Script(env), denormalize(goal)
        start = script.raw()
        blocks = target[5:].reshape(3, 3)
        moved = np.abs(blocks - start[5:].reshape(3, 3)).max(axis=1) > 0.01
        if g in GOAL_GROUPS["pick"]:
            (block,) = np.flatnonzero(moved)
            script.pick(block)
            script.move(target[:3], -1)
            script.hold(-1, 10)
        else:
            for block in sorted(np.flatnonzero(moved), key=lambda b: blocks[b, 2]):
                script.pick(block)
                script.place(blocks[block], lift=target[2] - blocks[block, 2])
            script.move(target[:3], 1)
            script.hold(1, 20)  # released: the tower must stand
        assert script.info["success"], (g, np.round(script.raw() - target, 3))
        assert env.sim.block_speed() < 1e-2, g
        if g not in GOAL_GROUPS["pick"]:
            # The gripper leaves: the tower still stands where it was built.
            placed = script.raw()[5:]
            script.move([*target[:2], SAFE_Z], 1)
            script.hold(1, 10)
            np.testing.assert_allclose(script.raw()[5:], placed, atol=2e-3)


def test_env_presets_and_budgets() -> None:
    cfg = base_config("stack3", ())
    assert (cfg.planner.kind, cfg.planner.mppi_gamma, cfg.planner.init_mean) == ("mppi", 10.0, None)
    assert (cfg.planner.samples, cfg.planner.iterations, cfg.planner.horizon) == (2000, 5, 50)
    assert (cfg.planner.init_std, cfg.planner.last_returns) == (0.5, 10)
    assert (cfg.go_explore.goal_steps, cfg.go_explore.subgoal_threshold) == (75, 1.0)
    assert (cfg.recent_window, cfg.replay_capacity) == (2000, 10_000_000)
    assert (cfg.eval_every, cfg.eval_episodes) == (133, 10)
    assert (cfg.behavior.td_negative_factor, cfg.behavior.actor_entropy) == (0.1, 1e-5)
    pixel = base_config("stack3-pixel", ())
    assert (pixel.planner.samples, pixel.model.cnn_depth) == (2000, 32)
    assert (pixel.replay_search.top_k, pixel.replay_capacity) == (100, 1_000_000)
    cpu = base_config("stack3", ("cpu",))
    assert (cpu.planner.samples, cpu.planner.horizon, cpu.model.deter) == (300, 50, 128)
    debug = base_config("stack3-pixel", ("debug",))
    assert (debug.planner.horizon, debug.eval_episodes, debug.model.cnn_depth) == (5, 1, 4)


# The real CLI with episodes cut to 25 steps, so that the evaluations (15 goals) take seconds.
SHORT_RUN = """
import sys
import peg.envs.stack3 as stack3
stack3.EPISODE_LENGTH = 25
from peg.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_debug_training_run_through_the_cli(tmp_path, name: str) -> None:
    logdir = tmp_path / name
    args = ["train", "--env", name, "--preset", "debug", "--steps", "300", "--no-progress"]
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
    assert evals and "eval/success/goal_14" in evals[-1]
    assert 0.0 <= evals[-1]["eval/success_towers3"] <= 1.0

"""Tests of the Super Mario Bros environment (needs the ``mario`` extra; scripts/test.sh
installs it)."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

pytest.importorskip("nes_py")
pytest.importorskip("gym_super_mario_bros")

from gymnasium.utils.env_checker import check_env

from peg.envs.mario import (
    FRAME_SKIP,
    NUM_ACTIONS,
    MarioEnv,
    discrete_action,
    load_goals,
)
from peg.envs.mario_goals import replay_goals
from peg.envs.registry import make_env

GOALS = load_goals()


def one_hot(i: int) -> np.ndarray:
    a = np.full(NUM_ACTIONS, -1.0, np.float32)
    a[i] = 1.0
    return a


@pytest.fixture(scope="module")
def env():
    e = make_env("mario")
    yield e
    e.close()


def test_env_checker(env):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)


def test_spaces_and_goal_shapes(env):
    obs, info = env.reset(options={"goal": env.eval_goals()[3]})
    assert obs["image"].shape == obs["goal"].shape == (64, 64, 3)
    assert obs["image"].dtype == np.uint8
    assert env.eval_goals().shape == (11, 4)
    assert info["state"].dtype == np.float32 and info["state"].shape == (4,)
    np.testing.assert_array_equal(obs["goal"], GOALS["frames"][3])
    assert env.action_space.shape == (7,)


def test_argmax_is_the_discrete_action():
    assert discrete_action(one_hot(4)) == 4
    assert discrete_action(np.linspace(-1, 1, 7)) == 6
    with pytest.raises(ValueError, match=r"action must have shape \(7,\), got \(2,\)"):
        discrete_action(np.zeros(2))


def test_one_agent_step_is_four_emulator_frames(env):
    env.reset(options={"goal": env.eval_goals()[0]})
    for k in range(1, 6):
        _, _, terminated, _, _ = env.step(one_hot(3))
        assert not terminated
        assert env.core.frames == FRAME_SKIP * k


def test_stored_goals_replay_exactly_and_are_ordered():
    frames, states = replay_goals(GOALS["actions"], GOALS["steps"])
    np.testing.assert_array_equal(frames, GOALS["frames"])
    np.testing.assert_array_equal(states, GOALS["states"])
    in_1_1 = GOALS["states"][:10]
    assert (in_1_1[:, 2:4] == (1, 1)).all() and (np.diff(in_1_1[:, 0]) > 0).all()
    assert tuple(GOALS["states"][10, 2:4]) == (1, 2)


def test_success_rules_true_at_goal_states_false_at_start(env):
    goals = env.eval_goals()
    _, info = env.reset(options={"goal": goals[1]})
    start = info["state"]
    for i, g in enumerate(goals):
        assert env.success(g, g)
        _, info = env.set_goal(g)
        if i > 0:
            assert not info["success"] and not info["success_state"], i
        assert not env.success(start, g) or i == 0
    # The pixel rule on the stored frames: each goal frame matches its own goal only.
    for i, frame in enumerate(GOALS["frames"]):
        env._frame = frame.copy()
        env.set_goal(goals[i])
        assert env._info()["success"]
    env.reset()


def test_pixel_success_along_the_scripted_run(env):
    """Playing the stored actions through the env reaches goal 2 under both rules."""
    goal = env.eval_goals()[2]
    env.reset(options={"goal": goal})
    for a in GOALS["actions"][: GOALS["steps"][2]]:
        _, _, terminated, _, info = env.step(one_hot(int(a)))
        assert not terminated
    assert info["success"] and info["success_state"] and info["pixel_mse"] == 0.0


# `peg train` with the mario horizon cut to 20 steps: the final evaluation alone would otherwise
# play 11 goals x 150 steps x 4 frames, about 30 s of emulator time on a shared 2-core CPU.
SHORT_HORIZON_TRAIN = """
import dataclasses, sys
from peg.envs import registry
info = registry.ENV_SPECS["mario"]
registry.ENV_SPECS["mario"] = dataclasses.replace(
    info, episode_length=20, kwargs={**info.kwargs, "episode_length": 20})
from peg.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_debug_training_run_through_the_cli(tmp_path):
    logdir = tmp_path / "run"
    cmd = [
        *(sys.executable, "-c", SHORT_HORIZON_TRAIN, "train", "--env", "mario"),
        *("--preset", "debug", "--picker", "replay-search", "--steps", "300"),
        *("--logdir", str(logdir), "--eval-every", "1000", "--no-progress"),
    ]
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert result.returncode == 0, result.stderr[-3000:]
    assert (logdir / "config.yaml").exists()
    assert '"eval/success_mean"' in (logdir / "metrics.jsonl").read_text()


def test_short_horizon_truncates():
    e = MarioEnv(episode_length=3)
    e.reset(options={"goal": e.eval_goals()[5]})
    truncs = [e.step(one_hot(1))[3] for _ in range(3)]
    assert truncs == [False, False, True]
    e.close()
    e.close()

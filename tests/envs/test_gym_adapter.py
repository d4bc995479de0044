"""The gymnasium goal-env adapter (``--env gym:ID``): a small protocol env written here, and
gymnasium-robotics' Point Maze and Ant Maze through the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

from peg.cli import main
from peg.envs.gym_adapter import GymEnvError, GymGoalEnv
from peg.envs.registry import make_env
from peg.errors import GoalError, UnknownNameError


class ToyGoalEnv(gym.Env):
    """A point on an unbounded line pair: the goal-env protocol with ``compute_reward`` (-1/0)
    and no settable goal; ``dict_obs=False`` or ``drop`` break it."""

    def __init__(self, dict_obs: bool = True, drop: str | None = None) -> None:
        box = spaces.Box(-np.inf, np.inf, (2,), np.float64)
        keys = {"observation": box, "achieved_goal": box, "desired_goal": box}
        keys.pop(drop, None)
        self.observation_space = spaces.Dict(keys) if dict_obs else box
        self.action_space = spaces.Box(-0.5, 0.5, (2,), np.float32)
        self._pos = np.zeros(2)

    def _obs(self) -> dict[str, np.ndarray]:
        return {"observation": self._pos.copy(), "achieved_goal": self._pos.copy(),
                "desired_goal": self._target.copy()}  # fmt: skip

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._pos = np.zeros(2)
        self._target = self.np_random.uniform(-2, 2, 2)
        return self._obs(), {}

    def step(self, action):
        self._pos = self._pos + np.asarray(action, np.float64)
        return self._obs(), 0.0, False, False, {}

    def compute_reward(self, achieved, desired, info):
        return -(np.linalg.norm(np.asarray(achieved) - desired, axis=-1) > 0.2).astype(np.float64)


gym.register("PegToyGoal-v0", entry_point=ToyGoalEnv, max_episode_steps=20)


def test_protocol_env_is_adapted() -> None:
    env = make_env("gym:PegToyGoal-v0")
    assert isinstance(env, GymGoalEnv) and env.episode_length == 20
    check_env(env, skip_render_check=True)
    # Unbounded spaces: bounds measured, finite, and the same for the same seed.
    assert np.isfinite(env.goal_low).all() and (env.goal_low < -1.5).all()
    again = make_env("gym:PegToyGoal-v0")
    np.testing.assert_array_equal(env.goal_high, again.goal_high)
    np.testing.assert_array_equal(env.eval_goals(), again.eval_goals())
    assert env.eval_goals().shape == (10, 2)
    other = make_env("gym:PegToyGoal-v0", seed=1, num_eval_goals=3)
    assert other.eval_goals().shape == (3, 2)
    assert not np.array_equal(other.eval_goals(), env.eval_goals()[:3])
    # State: (achieved_goal, observation); a goal's observation sets the duplicated dims too.
    obs, info = env.reset(seed=0, options={"goal": [0.1, -0.1]})
    assert obs["state"].shape == (4,) and info["success"]  # within 0.2 of the start
    np.testing.assert_allclose(obs["goal"], [0.1, -0.1, 0.1, -0.1])
    env.set_goal(np.array([1.0, 0.0]))
    for _ in range(2):
        obs, reward, _, _, info = env.step(np.array([1.0, 0.0], np.float32))  # +0.5 each
    assert info["success"] and reward == 1.0
    np.testing.assert_allclose(env.state_to_goal(obs["state"]), [1.0, 0.0])
    with pytest.raises(GoalError, match="outside the goal bounds"):
        env.set_goal(np.array([100.0, 0.0]))


def test_protocol_faults_are_one_line_errors() -> None:
    with pytest.raises(GymEnvError, match="not a Dict with keys observation"):
        GymGoalEnv("PegToyGoal-v0", {"dict_obs": False})
    with pytest.raises(GymEnvError, match="observation dict lacks 'achieved_goal'"):
        GymGoalEnv("PegToyGoal-v0", {"drop": "achieved_goal"})
    with pytest.raises(UnknownNameError, match="unknown gymnasium env id 'NoSuchEnv-v0'"):
        make_env("gym:NoSuchEnv-v0")
    env = GymGoalEnv("PegToyGoal-v0")
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(2, np.float32))


def _last_json(capsys) -> dict:
    return json.loads(capsys.readouterr().out.splitlines()[-1])


@pytest.mark.slow
def test_robotics_envs_train_evaluate_and_resume(tmp_path: Path, capsys) -> None:
    """Through the CLI (in this process: one import of torch and MuJoCo for both envs), short
    episodes (``--gym.kwargs max_episode_steps``) and a short prefill."""
    pytest.importorskip("gymnasium_robotics")
    for gid in ("PointMaze_UMaze-v3", "AntMaze_UMaze-v5"):
        run = tmp_path / gid
        train = ["train", "--env", f"gym:{gid}", "--preset", "debug", "--device", "cpu"]
        train += ["--gym.kwargs", "max_episode_steps=20", "--gym.eval-goals", "2"]
        train += ["--prefill", "40", "--eval-every", "40", "--logdir", str(run), "--no-progress"]
        assert main([*train, "--steps", "60"]) == 0, gid
        saved = yaml.safe_load((run / "config.yaml").read_text())["gym"]
        assert len(saved["eval_goal_values"]) == 4 and len(saved["goal_low"]) == 2
        capsys.readouterr()
        assert main([*train, "--steps", "80"]) == 0, gid
        assert _last_json(capsys)["env_steps"] == 80
        resumed = yaml.safe_load((run / "config.yaml").read_text())["gym"]
        assert resumed == saved  # the same bounds and evaluation goals on resume
        assert main(["eval", "--logdir", str(run)]) == 0, gid
        assert len(_last_json(capsys)["goals"]) == 2
    # Another number of evaluation goals is refused on resume, naming the flag, in one line.
    assert main([*train, "--steps", "80", "--gym.eval-goals", "3"]) == 2
    err = capsys.readouterr().err.strip()
    assert "gym.eval_goals was 2, now 3 (and 1 more)" in err and len(err) < 300, err
    assert main(["report", str(run)]) == 0
    assert (run / "report" / "report.html").is_file()
    assert list((run / "report").rglob("goal_map.png"))  # 2-d goals: a goal map on the floor


def test_robotics_env_passes_the_env_checker() -> None:
    pytest.importorskip("gymnasium_robotics")
    env = make_env("gym:PointMaze_UMaze-v3", make_kwargs={"max_episode_steps": 30})
    check_env(env, skip_render_check=True)

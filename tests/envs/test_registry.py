"""Tests of the environment registry."""

from __future__ import annotations

import numpy as np
import pytest

from peg.envs import registry
from peg.envs.base import GoalEnv
from peg.envs.pointmaze import PointMazeEnv
from peg.envs.registry import EnvInfo, describe_envs, env_info, env_names, make_env
from peg.errors import MissingExtraError, PegError, UnknownNameError


def test_names_and_unknown_name() -> None:
    names = env_names()
    assert names[:2] == ["pointmaze", "pointmaze-pixel"] and "walker" in names
    with pytest.raises(UnknownNameError) as excinfo:
        make_env("foo")
    assert str(excinfo.value) == f"unknown env 'foo'; valid choices: {', '.join(names)}"
    assert isinstance(excinfo.value, ValueError) and isinstance(excinfo.value, PegError)
    with pytest.raises(UnknownNameError):
        env_info("foo")


@pytest.mark.parametrize("name", ["pointmaze", "pointmaze-pixel"])
def test_info_matches_the_made_env(name: str) -> None:
    info = env_info(name)
    env = make_env(name, render_mode="rgb_array")
    assert isinstance(env, PointMazeEnv) and env.render_mode == "rgb_array"
    assert env.spec is not None and env.spec.id == name
    assert env.obs_key == info.obs_kind
    assert set(env.observation_space.spaces) == {info.obs_kind, "goal"}
    assert env.episode_length == info.episode_length
    assert len(env.eval_goals()) == info.num_eval_goals
    assert str(env.action_space) == info.action_space
    assert info.extra is None


def test_every_action_space_is_the_policys_range() -> None:
    """The agent acts in [-1, 1] in every env; each env maps that onto its own physical range."""
    for info in registry.ENV_SPECS.values():
        assert info.action_space.startswith("Box(-1.0, 1.0, ("), info.name


def test_physical_action_is_linear_and_exact_identity_for_unit_ranges() -> None:
    class UnitEnv(GoalEnv):
        pass

    actions = np.array([-1.0, -0.3, -0.0, 1e-30, 0.7, 1.0])
    np.testing.assert_array_equal(UnitEnv().physical_action(actions), actions)

    class OffsetEnv(GoalEnv):
        action_range = (0.0, 4.0)

    np.testing.assert_array_equal(OffsetEnv().physical_action(actions[[0, 4, 5]]), [0, 3.4, 4])
    np.testing.assert_array_equal(OffsetEnv().physical_action(np.array([-2.0, 5.0])), [0, 4])


def test_default_eval_goal_is_the_fixed_goal_and_draws_nothing() -> None:
    class FixedGoalsEnv(GoalEnv):
        def eval_goals(self) -> np.ndarray:
            return np.arange(6, dtype=np.float32).reshape(3, 2)

    env, rng = FixedGoalsEnv(), np.random.default_rng(0)
    state = rng.bit_generator.state
    for i, goal in enumerate(env.eval_goals()):
        np.testing.assert_array_equal(env.eval_goal(i, rng), goal)
    assert rng.bit_generator.state == state


def test_describe_envs() -> None:
    rows = describe_envs()
    assert [row["name"] for row in rows] == env_names()
    for row in rows:
        assert {"name", "obs_kind", "action_space", "episode_length", "num_eval_goals"} <= set(row)
    assert rows[1]["obs_kind"] == "image" and rows[1]["num_eval_goals"] == 11


def test_missing_extra_is_reported(monkeypatch: pytest.MonkeyPatch) -> None:
    fake = EnvInfo(
        name="fake",
        obs_kind="state",
        episode_length=10,
        num_eval_goals=1,
        description="needs a package that is not installed",
        extra="mujoco",
        entry_point="peg_no_such_module.env:FakeEnv",
        action_space="Box(-1.0, 1.0, (1,), float32)",
    )
    monkeypatch.setitem(registry.ENV_SPECS, "fake", fake)
    assert "fake" in env_names()  # registered without importing anything
    with pytest.raises(MissingExtraError, match=r"pip install 'peg\[mujoco\]'"):
        make_env("fake")

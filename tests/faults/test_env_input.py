"""Bad environments of issue 23 (``--env gym:ID``, ``--pointmaze.layout FILE``, goals an env
cannot take): exit code 2 and one clear line, no traceback, nothing written; counted in the
tally's ``bad inputs``."""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from faultkit import TALLY
from gymnasium import spaces
from test_bad_input import _one_clear_line

from peg.cli import main
from peg.envs.registry import make_env
from peg.errors import GoalError

OPEN = """\
+---+---+---+
| S         |
+   +---+   +
|       | G |
+---+---+---+
"""
WALLED_OFF = """\
+---+---+---+
| S     |   |
+   +---+   +
|       |   |
+---+---+---+
"""
"""Cells (2, 0) and (2, 1) cannot be reached from S."""


class NoAchievedGoal(gym.Env):
    """A dict observation without ``achieved_goal``."""

    observation_space = spaces.Dict(
        {k: spaces.Box(-1, 1, (2,)) for k in ("observation", "desired_goal")}
    )
    action_space = spaces.Box(-1, 1, (2,))


gym.register("PegFaultNoAchievedGoal-v0", entry_point=NoAchievedGoal, max_episode_steps=10)
gym.register(
    "PegFaultNeedsExtra-v0", entry_point="peg_not_installed_extra:Env", max_episode_steps=10
)


def _layout(tmp: Path, name: str, text: str) -> str:
    path = tmp / f"{name}.txt"
    path.write_text(text)
    return str(path)


def _cases(tmp: Path) -> list[tuple[list[str], str]]:
    gym_env = ["--preset", "debug", "--env"]
    ragged = _layout(tmp, "ragged", OPEN.replace("| S         |", "| S        |"))
    no_start = _layout(tmp, "no_start", OPEN.replace("S", " "))
    unreachable = _layout(tmp, "unreachable", WALLED_OFF.replace("|       |   |", "|       | G |"))
    bad_mark = _layout(tmp, "bad_mark", OPEN.replace("G", "X"))
    open_file = _layout(tmp, "open", OPEN)
    return [
        ([*gym_env, "gym:NoSuchEnv-v0"], "unknown gymnasium env id 'NoSuchEnv-v0'"),
        ([*gym_env, "gym:"], "env 'gym:' needs a gymnasium id"),
        ([*gym_env, "gym:CartPole-v1"], "observation space is Box"),
        ([*gym_env, "gym:PegFaultNoAchievedGoal-v0"], "observation dict lacks 'achieved_goal'"),
        ([*gym_env, "gym:PegFaultNeedsExtra-v0"], "needs a package that is not installed"),
        ([*gym_env, "gym:CartPole-v1", "--gym.kwargs", "no-equals"], "is not key=value"),
        (
            [*gym_env, "gym:CartPole-v1", "--gym.kwargs", "max_episode_steps=5"],
            "seq_len 10 can never be sampled: episodes of 'gym:CartPole-v1' have 6 rows",
        ),
        (["--preset", "debug", "--pointmaze.layout", ragged], "ragged layout"),
        (["--preset", "debug", "--pointmaze.layout", no_start], "needs exactly one start cell"),
        (["--preset", "debug", "--pointmaze.layout", unreachable], "is unreachable from 'S'"),
        (["--preset", "debug", "--pointmaze.layout", bad_mark], "unknown cell mark 'X'"),
        (["--preset", "debug", "--pointmaze.layout", str(tmp / "none")], "cannot read maze"),
        (
            ["--preset", "debug", "--env", "walker", "--pointmaze.layout", open_file],
            "pointmaze.layout applies to pointmaze, pointmaze-pixel only",
        ),
    ]


def test_bad_env_table(tmp_path, capsys):
    for args, expected in _cases(tmp_path):
        logdir = tmp_path / "run"
        code = main(["train", *args, "--logdir", str(logdir)])
        err = capsys.readouterr().err
        assert code == 2, (args, err)
        _one_clear_line(err, expected, args)
        assert not logdir.exists(), args
        TALLY["bad inputs"] += 1


def test_unknown_id_without_the_robotics_extra_names_the_pip_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "gymnasium_robotics", None)  # import fails
    logdir = tmp_path / "run"
    code = main(["train", "--env", "gym:NoSuchMaze-v9", "--logdir", str(logdir)])
    assert code == 2
    _one_clear_line(capsys.readouterr().err, "pip install 'peg[robotics]'", "no robotics")
    assert not logdir.exists()
    TALLY["bad inputs"] += 1


def test_goals_an_env_cannot_take_are_one_line_errors(tmp_path):
    """A goal outside the goal bounds (any env) or in a cell unreachable from the start (a
    layout with walled-off cells) raises `GoalError` with one line naming it."""
    with pytest.warns(UserWarning, match="2 cells are unreachable"):
        maze = make_env("pointmaze", layout=_layout(tmp_path, "walled", WALLED_OFF))
    cases = [
        (make_env("pointmaze"), [10.0, 0.0], "outside the goal bounds in dimension 0"),
        (maze, [2.0, 0.0], "is in cell (2, 0), which is unreachable from the start cell"),
        (maze, [0.0, -0.6], "outside the goal bounds in dimension 1"),
    ]
    for env, goal, expected in cases:
        env.reset(seed=0)
        with pytest.raises(GoalError, match=r"^[^\n]*$") as caught:
            env.set_goal(np.float32(goal))
        assert expected in str(caught.value), (goal, caught.value)
        TALLY["bad inputs"] += 1

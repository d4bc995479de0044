"""`GoalEnv.render_state` of the MuJoCo state envs and `peg figures` on a stack3 run (`mujoco`
extra): rendered goals and final frames, the state-dimension open-loop figure."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import imageio.v3 as iio
import numpy as np
import pytest

from peg.envs.base import GoalEnv
from peg.envs.registry import make_env
from peg.report import figures

MUJOCO_ENVS = ("walker", "antmaze", "stack3")
SIZE = 64


def panel_grid_size(rows: int, cols: int, dpi: int = 100) -> tuple[int, int]:
    """(height, width) in pixels of an image grid of `rows` x `cols` panels."""
    inch = figures.PANEL_INCHES
    return round((rows * inch + figures.TITLE_INCHES) * dpi), round(cols * inch * dpi)


def dims_size(dims: int, dpi: int = 100) -> tuple[int, int]:
    width, height = figures.dims_figure_size(dims)
    return round(height * dpi), round(width * dpi)


@pytest.fixture(scope="module", params=MUJOCO_ENVS)
def env(request) -> GoalEnv:
    env = make_env(request.param)
    yield env
    env.close()


def test_render_state_is_an_image_of_the_state(env: GoalEnv) -> None:
    goals = env.eval_goals()
    env.reset(seed=0, options={"goal": goals[0]})
    for _ in range(5):
        *_, info = env.step(env.action_space.sample())
    before = info["state"].copy()
    first = env.render_state(goals[0], size=SIZE)
    assert first.shape == (SIZE, SIZE, 3) and first.dtype == np.uint8
    assert first.std() > 5  # not blank
    # Another state, another image; drawing the same state again gives the same image.
    other = env.render_state(before, size=SIZE)
    assert np.abs(first.astype(np.int16) - other).mean() > 0.5
    np.testing.assert_array_equal(env.render_state(goals[0], size=SIZE), first)
    # The goal marker is drawn (here at the state itself, so that it is in view).
    marked = env.render_state(before, goal=before, size=SIZE)
    assert (marked != other).any(axis=-1).sum() > 10
    # The running episode is untouched.
    np.testing.assert_array_equal(env.state, before)
    with pytest.raises(ValueError, match="state must be a finite vector of shape"):
        env.render_state(before[:-1])
    with pytest.raises(ValueError, match="image size must be in 1"):
        env.render_state(before, size=10_000)


def test_render_state_default_and_image_only_envs() -> None:
    with pytest.raises(NotImplementedError, match="GoalEnv cannot render"):
        GoalEnv().render_state(np.zeros(2))
    maze = make_env("pointmaze")
    assert maze.render_state(np.array([3.0, 4.0]), np.array([0.0, 0.0])).shape == (256, 256, 3)
    assert maze.position_map() is not None
    assert make_env("stack3").position_map() is None


def test_mario_state_has_no_frame() -> None:
    pytest.importorskip("nes_py")
    mario = make_env("mario")
    with pytest.raises(NotImplementedError, match="mario cannot render a state vector"):
        mario.render_state(mario.eval_goals()[0])


def test_open_loop_dims_one_panel_per_dimension(tmp_path) -> None:
    rng = np.random.default_rng(0)
    truth = rng.normal(size=(26, 14)).cumsum(0)
    out = figures.plot_open_loop_dims(truth, truth + 0.3, 5, tmp_path / "ol.png")
    image = iio.imread(out)
    assert image.shape[:2] == dims_size(14) == (round((3 * 1.2 + 0.6) * 100), 6 * 180)
    assert image.std() > 10
    with pytest.raises(ValueError, match="truth and pred must be"):
        figures.plot_open_loop_dims(truth, truth[:, :3], 5, tmp_path / "bad.png")


# The real CLI with stack3 episodes cut to 25 steps (training and the 15 evaluation episodes).
SHORT_RUN = """
import sys
import peg.envs.stack3 as stack3
stack3.EPISODE_LENGTH = 25
from peg.cli import main
sys.exit(main(sys.argv[1:]))
"""


def short_peg(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", SHORT_RUN, *args],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )


@pytest.mark.slow
def test_stack3_run_figures_end_to_end(tmp_path) -> None:
    logdir = tmp_path / "stack3"
    train = short_peg(
        "train",
        "--env",
        "stack3",
        "--preset",
        "debug",
        "--steps",
        "150",
        "--prefill",
        "100",
        "--no-progress",
        "--logdir",
        str(logdir),
    )
    assert train.returncode == 0, train.stderr
    out = short_peg("figures", "--logdir", str(logdir), "--goal", "9")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    names = sorted(p.name for p in (logdir / "figures").iterdir())
    assert names == ["eval_goal_9.gif", "final_states.png", "memory.png", "open_loop.png"]
    for name in names:
        assert (logdir / "figures" / name).stat().st_size > 2_000
    assert iio.imread(result["open_loop"]).shape[:2] == dims_size(14)
    final = iio.imread(result["final_states"])
    assert final.shape[:2] == panel_grid_size(2, 15)  # goals above, final frames below
    assert final[..., :3].std() > 10
    assert len(result["success"]) == 15
    gif = iio.imread(result["gif"], index=None)
    assert 2 <= len(gif) <= 26 and gif.shape[1:3] == (256, 2 * 256 + 8)
    assert gif[0, :, -256:, :3].std() > 5  # the goal beside each frame


def test_goal_strip_has_one_panel_per_goal(tmp_path) -> None:
    env = make_env("pointmaze")
    out = figures.goal_strip_figure(env, tmp_path / "goals.png", columns=4)
    image = iio.imread(out)
    assert image.shape[:2] == panel_grid_size(3, 4)  # 11 goals: 3 rows of 4
    # The empty twelfth panel is blank: its centre is the figure background.
    height, width = image.shape[:2]
    centre = image[height - height // 6, width - width // 8, :3]
    assert (centre == 255).all()

"""Figures: layouts read back from the files, state-env variants, `peg figures` on a pixel run."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from peg.envs.registry import make_env
from peg.report import figures
from peg.run.driver import rollout
from peg.run.evaluate import goal_episodes
from peg.run.schedules import EpisodePlan

PEG = [sys.executable, "-m", "peg.cli"]
IMAGE = (64, 64, 3)


def peg(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*PEG, *args],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )


def digest(root: Path, skip: str) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.relative_to(root).parts[0] != skip
    }


def random_episode(env, seed: int = 0) -> dict[str, np.ndarray]:
    (ep,) = rollout(
        [env],
        None,
        [EpisodePlan(achiever_first=True, hand_over=False)],
        lambda i, lat, s: env.eval_goals()[2],
        seeds=[seed],
        rng=np.random.default_rng(seed),
    )
    return ep


def panel_grid_size(rows: int, cols: int, dpi: int = 100) -> tuple[int, int]:
    """(height, width) in pixels of an image grid of `rows` x `cols` panels."""
    inch = figures.PANEL_INCHES
    return round((rows * inch + figures.TITLE_INCHES) * dpi), round(cols * inch * dpi)


def test_open_loop_images_three_rows_of_frames(tmp_path):
    rng = np.random.default_rng(0)
    truth = rng.integers(0, 256, (51, *IMAGE), dtype=np.uint8)
    out = figures.plot_open_loop_images(truth, truth[::-1], 5, tmp_path / "ol.png", columns=8)
    image = iio.imread(out)
    assert image.shape[:2] == panel_grid_size(3, 8)
    assert image.std() > 10  # not blank


def test_final_states_two_rows_one_column_per_goal(tmp_path):
    goals = [np.full(IMAGE, 40 * i, np.uint8) for i in range(5)]
    success = [True, False, True, False, True]
    out = figures.plot_final_states(goals, goals[::-1], success, tmp_path / "f.png")
    assert iio.imread(out).shape[:2] == panel_grid_size(2, 5)


def test_gif_shows_each_frame_beside_the_goal(tmp_path):
    env = make_env("pointmaze-pixel")
    ep = random_episode(env)
    out = figures.episode_gif(env, ep, tmp_path / "ep.gif", size=128)
    frames = iio.imread(out, index=None)
    gap = 128 // 32
    # Identical consecutive frames may be merged by the GIF writer; sizes are exact.
    assert 2 <= len(frames) <= len(ep["action"])
    assert frames.shape[1:3] == (128, 2 * 128 + gap)
    goal = figures._upscale(env.goal_observation(ep["goal"]), 128)
    np.testing.assert_array_equal(frames[0][:, -128:, :3], goal)
    np.testing.assert_array_equal(frames[0][:, :128, :3], figures._upscale(ep["image"][0], 128))


def test_memory_goal_image_per_episode_costs_a_fiftieth_of_per_step(tmp_path):
    state, pixel = make_env("pointmaze"), make_env("pointmaze-pixel")
    image_bytes = int(np.prod(IMAGE))
    s = figures.replay_bytes_per_step(state)
    p = figures.replay_bytes_per_step(pixel)
    per_episode = figures.replay_bytes_per_step(pixel, goal_image="episode")
    per_step = figures.replay_bytes_per_step(pixel, goal_image="step")
    # Rows per episode 51 over 50 steps: every per-step byte costs 51/50 per step.
    assert p - s == pytest.approx(image_bytes * 51 / 50)
    assert per_episode - p == pytest.approx(image_bytes / 50)
    assert per_step - p == pytest.approx(image_bytes * 51 / 50)
    out = figures.plot_memory({"state": s, "pixel": p, "per step": per_step}, tmp_path / "m.png")
    assert iio.imread(out).shape[:2] == (round((0.5 * 3 + 1.2) * 100), 700)


def test_state_env_figures_use_the_renderer(tmp_path, agent, maze):
    ep = random_episode(maze)
    out = figures.open_loop_figure(agent, maze, ep, tmp_path / "ol.png", context=5)
    assert iio.imread(out).shape[:2] == (450, 450)
    pred = figures.open_loop(agent, ep, "state", 5)
    assert pred.shape == ep["state"].shape and pred.dtype == np.float32
    goals = maze.eval_goals()[:3]
    episodes = goal_episodes([maze, make_env("pointmaze")], agent, goals, np.random.default_rng(0))
    assert [tuple(e["goal"]) for e in episodes] == [tuple(g) for g in goals]
    out = figures.final_states_figure(maze, goals, episodes, tmp_path / "fs.png")
    assert iio.imread(out).shape[:2] == panel_grid_size(2, 3)
    frames = iio.imread(figures.episode_gif(maze, episodes[0], tmp_path / "e.gif"), index=None)
    assert frames.shape[1:3] == (256, 2 * 256 + 8)


@pytest.fixture(scope="module")
def pixel_run(tmp_path_factory):
    logdir = tmp_path_factory.mktemp("runs") / "px"
    train = peg(
        "train",
        "--env",
        "pointmaze-pixel",
        "--preset",
        "debug",
        "--picker",
        "replay-search",
        "--steps",
        "300",
        "--logdir",
        str(logdir),
        "--no-progress",
    )
    assert train.returncode == 0, train.stderr
    before = digest(logdir, skip="figures")
    out = peg("figures", "--logdir", str(logdir), "--goal", "2")
    assert out.returncode == 0, out.stderr
    return logdir, json.loads(out.stdout.strip().splitlines()[-1]), before


@pytest.mark.slow
def test_pixel_run_figures_end_to_end(pixel_run):
    logdir, result, before = pixel_run
    assert result["env_steps"] == 300
    assert digest(logdir, skip="figures") == before  # only figures/ was written
    names = sorted(p.name for p in (logdir / "figures").iterdir())
    assert names == ["eval_goal_2.gif", "final_states.png", "memory.png", "open_loop.png"]
    for name in names:
        assert (logdir / "figures" / name).stat().st_size > 2_000
    assert iio.imread(result["open_loop"]).shape[:2] == panel_grid_size(3, 10)
    assert iio.imread(result["final_states"]).shape[:2] == panel_grid_size(2, 11)
    gif = iio.imread(result["gif"], index=None)
    assert gif.shape[1:3] == (256, 2 * 256 + 8)
    assert len(result["success"]) == 11
    rerun = peg("figures", "--logdir", str(logdir), "--episode", "0", "--context", "3")
    assert rerun.returncode == 0, rerun.stderr
    bad = peg("figures", "--logdir", str(logdir / "nope"))
    assert bad.returncode == 2 and "is not a run directory" in bad.stderr

"""Success curves read back what the logger wrote."""

from __future__ import annotations

from pathlib import Path

from peg.report.curves import eval_curve, plot_success
from peg.run.logger import Logger


def test_curves_from_a_logged_run(tmp_path):
    logger = Logger(tmp_path, tensorboard=False)
    logger.log(100, {"train/wm/loss": 1.0})
    logger.log(
        200,
        {
            "eval/success_mean": 0.25,
            "eval/success/goal_0": 0.0,
            "eval/success/goal_10": 1.0,
            "time/elapsed": 3600.0,
        },
    )
    logger.log(
        400,
        {
            "eval/success_mean": 0.5,
            "eval/success/goal_0": 1.0,
            "eval/success/goal_10": 1.0,
            "time/elapsed": 7200.0,
        },
    )
    logger.close()
    with open(tmp_path / "metrics.jsonl", "a") as f:
        f.write('{"step": 500, "eval/success_me')  # a half-written last line is ignored
    curve = eval_curve(tmp_path)
    assert curve["steps"] == [200, 400]
    assert curve["hours"] == [1.0, 2.0]
    assert curve["success_mean"] == [0.25, 0.5]
    assert curve["goal_0"] == [0.0, 1.0] and curve["goal_10"] == [1.0, 1.0]
    out = plot_success({"run": tmp_path}, tmp_path / "fig" / "curve.png", "goal_0")
    assert out.stat().st_size > 5_000 and out.read_bytes()[:4] == b"\x89PNG"


def test_logger_repairs_half_written_tail_and_keeps_it(tmp_path):
    path = tmp_path / "metrics.jsonl"
    path.write_text('{"step": 1, "a": 1.0}\n{"step": 2, "a"')
    logger = Logger(tmp_path, tensorboard=False)
    logger.log(3, {"a": 3.0})
    logger.close()
    lines = path.read_text().splitlines()
    assert lines == ['{"step": 1, "a": 1.0}', '{"step": 3, "a": 3.0}']
    # Appended, one cut line per line: a later repair never overwrites an earlier one.
    assert (tmp_path / "metrics.jsonl.partial").read_text() == '{"step": 2, "a"\n'


def _config(logdir, layout=None, env="pointmaze") -> None:
    from peg.config import base_config
    from peg.run.rundir import write_config

    write_config(logdir, base_config(env, ("debug",), layout))


def test_reports_of_pixel_runs_have_goal_maps_and_other_envs_none(tmp_path):
    """The goal map needs x-y states and goals: Point Maze runs have it, pixel ones too (their
    episodes keep the underlying state and the goal vector); 3-Block Stack runs have none."""
    import numpy as np

    from peg.replay import Replay
    from peg.report.build import make_report

    for env in ("pointmaze-pixel", "stack3"):
        _config(tmp_path / "runs" / env, env=env)
        replay = Replay(10_000, tmp_path / "runs" / env / "replay")
        replay.add(
            {
                "state": np.zeros((51, 2 if env != "stack3" else 14), np.float32),
                "action": np.zeros((51, 2 if env != "stack3" else 4), np.float32),
                "is_first": np.eye(1, 51, dtype=bool)[0],
                "goal": np.ones(2 if env != "stack3" else 9, np.float32),
            }
        )
    make_report([tmp_path / "runs"], tmp_path / "report")
    maps = sorted(p.parent.name for p in (tmp_path / "report").rglob("goal_map.png"))
    assert maps == ["pointmaze-pixel"]


def test_goal_map_shows_goals_and_reached_positions(tmp_path):
    import imageio.v3 as iio
    import numpy as np

    from peg.replay import Replay
    from peg.report.goal_map import goals_and_reached, plot_goal_maps

    _config(tmp_path)
    replay = Replay(10_000, tmp_path / "replay")
    for i in range(8):
        states = np.linspace([0, 0], [i, i], 51).astype(np.float32)
        replay.add(
            {
                "state": states,
                "action": np.zeros((51, 2), np.float32),
                "is_first": np.eye(1, 51, dtype=bool)[0],
                "goal": np.array([9, 9 - i], np.float32),
            }
        )
    found = goals_and_reached(tmp_path)
    assert np.allclose(found.goal[3], [9, 6]) and np.allclose(found.reached[5], [5, 5])
    assert found.index.tolist() == list(range(8))
    assert found.env_steps.tolist() == [50 * (i + 1) for i in range(8)]
    out = plot_goal_maps({"a": tmp_path, "b": tmp_path}, tmp_path / "map.png", windows=2)
    image = iio.imread(out)
    assert image.shape[0] > 400 and image.shape[1] > 400  # two rows, two columns of maps


def test_goal_maps_at_env_steps_show_the_hand_over_of_that_window(tmp_path):
    """`--goal-maps STEP...`: each map holds the episodes of the window up to its step, with
    the position where the achiever handed over; a step the run has not reached says so."""
    import numpy as np

    from peg.cli import main
    from peg.replay import Replay
    from peg.report.goal_map import episode_ends, hand_over_position, read_goal_episodes

    _config(tmp_path)
    replay = Replay(10_000, tmp_path / "replay")
    for i in range(6):
        states = np.full((51, 2), 0.0, np.float32)
        states[9:] = i  # the explorer's first action (led to row 10) was taken at x = y = i
        achiever = np.arange(51) < 10
        replay.add(
            {
                "state": states,
                "action": np.zeros((51, 2), np.float32),
                "is_first": np.eye(1, 51, dtype=bool)[0],
                "achiever": achiever,
                "goal": np.array([9, i], np.float32),
            }
        )
    ends = episode_ends(tmp_path)
    assert [e[2] for e in ends] == [50, 100, 150, 200, 250, 300]
    window = read_goal_episodes([e for e in ends if 200 - 100 < e[2] <= 200])
    assert window.index.tolist() == [2, 3] and window.reached[:, 0].tolist() == [2, 3]
    explorer_only = {"state": np.arange(6.0).reshape(3, 2), "achiever": np.zeros(3, bool)}
    assert hand_over_position(explorer_only).tolist() == [4, 5]  # no hand-over: the last state
    out = tmp_path / "maps"
    assert main(["report", str(tmp_path), "--goal-maps", "200", "1000", "--out", str(out)]) == 0
    assert (out / "goal_maps.png").stat().st_size > 0
    assert main(["report", str(tmp_path), "--goal-maps", "-5", "--out", str(out)]) == 2


def test_goal_map_draws_the_runs_own_layout(tmp_path):
    """A run on a layout file is drawn on that layout (its size and walls), not the shipped
    maze; a run without one on the shipped maze."""
    import numpy as np

    from peg.envs.pointmaze import PointMazeCore, load_layout
    from peg.report.goal_map import run_map

    layout = str(Path(__file__).parents[1] / "envs" / "data" / "maze_8x6.txt")
    custom, shipped = tmp_path / "custom", tmp_path / "shipped"
    _config(custom, layout)
    _config(shipped)
    image, extent = run_map(custom)
    maze = load_layout(layout)
    assert (maze.width, maze.height) == (8, 6) and extent == maze.view
    np.testing.assert_array_equal(image, PointMazeCore(maze).background(256))
    image, extent = run_map(shipped)
    assert extent == (-0.5, 9.5, -0.5, 9.5)
    np.testing.assert_array_equal(image, PointMazeCore().background(256))
    assert not np.array_equal(image, run_map(custom)[0])

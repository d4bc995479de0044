"""Success curves read back what the logger wrote."""

from __future__ import annotations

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
    assert (tmp_path / "metrics.jsonl.partial").read_text() == '{"step": 2, "a"'

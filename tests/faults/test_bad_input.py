"""Bad command lines and config values: exit code 2, one clear line on stderr, no traceback, and
an existing run directory left byte for byte as it was.

The table runs in-process through `peg.cli.main` (seconds, not a process start per case); a few
cases also run as real processes to check what a shell sees.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import pytest
import torch
from faultkit import TALLY, peg, tree_digest

from peg.cli import main
from peg.envs import registry
from peg.errors import MissingExtraError


def _cases(tmp: Path, run: Path) -> list[tuple[list[str], str]]:
    a_file = tmp / "a-file"
    a_file.write_text("x")
    # Root may write where permission bits forbid, but not into /proc.
    locked = Path("/proc") if os.geteuid() == 0 else tmp / "locked"
    if locked != Path("/proc"):
        locked.mkdir(exist_ok=True)
        locked.chmod(0o500)
    train = ["train", "--preset", "debug", "--logdir", str(run)]
    binary = tmp / "binary.yaml"
    binary.write_bytes(b"\x00\xff\xfe\x80 not text")
    spec = tmp / "sweep.yaml"
    spec.write_text("base: {preset: [debug], steps: 100}\nseeds: [0]\n")
    cases = [
        # names
        (["train", "--env", "nope"], "unknown env 'nope'; valid choices: pointmaze"),
        (["train", "--preset", "huge"], "unknown preset 'huge'; valid choices: paper, cpu, debug"),
        ([*train, "--method", "magic"], "unknown method 'magic'; valid choices: peg"),
        ([*train, "--picker", "oracle"], "unknown picker 'oracle'; valid choices: peg"),
        (
            [*train, "--env", "mario", "--picker", "random"],
            "picker 'random' proposes goal vectors, which 'mario' cannot render; valid choices",
        ),
        (
            [*train, "--env", "mario"],
            "picker 'peg' proposes goal vectors, which 'mario' cannot render; valid choices",
        ),
        ([*train, "--schedule", "later"], "unknown schedule 'later'; valid choices: go-explore"),
        ([*train, "--device", "tpu"], "--device"),
        ([*train, "--precision", "fp8"], "--precision"),
        ([*train, "--planner.kind", "gradient"], "--planner.kind"),
        ([*train, "--novelty.full-policy", "lifo"], "--novelty.full-policy"),
        ([*train, "--no-such-flag", "1"], "no-such-flag"),
        (["frobnicate"], "unknown command 'frobnicate'"),
        # missing values and wrong types
        (["train", "--preset"], "argument --preset: expected at least one argument"),
        (["train", "--env"], "argument --env: expected one argument"),
        ([*train, "--steps", "abc"], "--steps"),
        ([*train, "--steps", "1e3"], "--steps"),
        ([*train, "--model.deter", "1.5"], "--model.deter"),
        ([*train, "--recent-batch", "maybe"], "Unrecognized options: maybe"),
        # out of range
        ([*train, "--steps", "-5"], "steps must be a positive integer, got -5"),
        ([*train, "--batch", "0"], "batch must be a positive integer, got 0"),
        ([*train, "--envs", "0"], "envs must be a positive integer, got 0"),
        ([*train, "--eval-every", "0"], "eval_every must be a positive integer, got 0"),
        ([*train, "--checkpoint-every", "-1"], "checkpoint_every must be a positive integer"),
        ([*train, "--prefill", "-1"], "prefill must be >= 0, got -1"),
        ([*train, "--recent-window", "-1"], "recent_window must be >= 0, got -1"),
        ([*train, "--behavior.discount", "1.5"], "behavior.discount must be in (0, 1]"),
        ([*train, "--behavior.lam", "0"], "behavior.lam must be in (0, 1]"),
        ([*train, "--behavior.ensemble", "1"], "behavior.ensemble needs at least 2 heads"),
        ([*train, "--behavior.slow-target-every", "0"], "behavior.slow_target_every must be a"),
        ([*train, "--behavior.td-positives", "0"], "behavior.td_positives must be a positive"),
        ([*train, "--model.hidden", "0"], "model.hidden must be a positive integer, got 0"),
        ([*train, "--model.lr", "-1"], "model.lr must be > 0, got -1.0"),
        ([*train, "--behavior.actor-lr", "0"], "behavior.actor_lr must be > 0, got 0.0"),
        ([*train, "--model.grad-clip", "0"], "model.grad_clip must be > 0, got 0.0"),
        ([*train, "--planner.init-std", "0"], "planner.init_std must be > 0, got 0.0"),
        ([*train, "--go-explore.goal-steps", "-1"], "go_explore.goal_steps must be >= 0"),
        ([*train, "--density.bandwidth", "0"], "density.bandwidth must be > 0"),
        ([*train, "--seed", "-1"], "seed must be in [0, 2**32), got -1"),
        ([*train, "--seed", str(2**32)], "seed must be in [0, 2**32)"),
        # values that cannot work together or with the environment
        ([*train, "--seq-len", "1"], "seq_len must be >= 2 (one transition), got 1"),
        ([*train, "--seq-len", "52"], "seq_len 52 can never be sampled: episodes of 'pointmaze'"),
        ([*train, "--novelty.neighbors", "60"], "novelty.neighbors (60) must not exceed"),
        ([*train, "--planner.init-mean", "1", "2", "3"], "planner.init_mean has 3 values"),
        ([*train, "--planner.search-high", "1"], "planner.search_high has 1 values"),
        ([*train, "--batch", "5"], "batch was 4, now 5"),
        ([*train, "--force-config", "--model.deter", "32"], "does not fit this config"),
        # run directories
        (["train", "--preset", "debug", "--logdir", str(a_file)], "is not a directory"),
        (["train", "--preset", "debug", "--logdir", str(a_file / "run")], "which is a file"),
        (["train", "--preset", "debug", "--logdir", str(locked / "run")], "is not writable"),
        (["train", "--preset", "debug", "--logdir", ""], "logdir must not be empty"),
        # the other commands
        (["eval"], "peg eval: the following arguments are required: --logdir"),
        (["eval", "--logdir", str(tmp / "missing")], "is not a run directory"),
        (["eval", "--logdir", str(run), "--episodes", "0"], "--episodes must be a positive"),
        (["eval", "--logdir", str(run), "--episodes", "x"], "argument --episodes: invalid int"),
        (["envs", "--all"], "peg envs: unrecognized arguments: --all"),
        (["bench", "nope"], "argument what: invalid choice: 'nope'"),
        (["bench", "update", "--repeats", "0"], "--repeats must be a positive integer, got 0"),
        # issue 25: seeds out of range, files where directories go, non-finite floats
        (["eval", "--logdir", str(run), "--seed", "-1"], "--seed must be in [0, 2**32), got -1"),
        (["eval", "--logdir", str(run), "--seed", str(2**70)], "--seed must be in [0, 2**32)"),
        (["figures", "--logdir", str(run), "--seed", "-1"], "--seed must be in [0, 2**32)"),
        (["sweep", str(binary)], "binary.yaml is not a text file, so not a sweep file"),
        (["sweep", str(spec), "--dir", str(a_file)], f"sweep directory '{a_file}' exists and"),
        (["report", str(run), "--out", str(a_file)], f"--out '{a_file}' exists and is not a"),
        (["report", str(run), "--out", str(a_file / "r")], "which is a file"),
        (["report", str(run), "--out", str(locked / "r")], "is not writable"),
        ([*train, "--model.lr", "inf"], "model.lr must be a finite number, got inf"),
        ([*train, "--behavior.td-negative-factor", "nan"], "behavior.td_negative_factor must be"),
        ([*train, "--model.free-nats", "nan"], "model.free_nats must be a finite number, got nan"),
        ([*train, "--behavior.actor-entropy", "nan"], "behavior.actor_entropy must be a finite"),
        ([*train, "--go-explore.subgoal-threshold", "nan"], "go_explore.subgoal_threshold must"),
        ([*train, "--model.grad-clip", "inf"], "model.grad_clip must be a finite number"),
        ([*train, "--planner.init-std", "inf"], "planner.init_std must be a finite number"),
        ([*train, "--model.weight-decay", "nan"], "model.weight_decay must be a finite number"),
        ([*train, "--go-explore.subgoal-threshold", "-1"], "go_explore.subgoal_threshold must be"),
        (
            ["train", "--preset", "debug", "--logdir", str(run / "replay")],
            f"is inside the run directory '{run.resolve()}'",
        ),
    ]
    if not torch.cuda.is_available():
        cases.append(([*train, "--device", "cuda"], "device 'cuda' requested but no CUDA"))
    return cases


def _one_clear_line(err: str, expected: str, what) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, (what, err)
    assert "Traceback" not in err, (what, err)
    assert lines[0].startswith("peg: error: "), (what, lines[0])
    assert expected in lines[0], (what, lines[0])


def test_bad_input_table(reference_run, tmp_path, capsys):
    before = tree_digest(reference_run)
    cases = _cases(tmp_path, reference_run)
    for args, expected in cases:
        code = main(args)
        err = capsys.readouterr().err
        assert code == 2, (args, err)
        _one_clear_line(err, expected, args)
        assert tree_digest(reference_run) == before, args
    TALLY["bad inputs"] += len(cases)


def test_no_command_prints_the_usage_to_stderr(capsys):
    assert main([]) == 2
    out, err = capsys.readouterr()
    assert not out and err.startswith("usage: peg COMMAND")
    TALLY["bad inputs"] += 1


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--steps", "abc"], "--steps"),
        (["--seq-len", "52"], "seq_len 52 can never be sampled"),
        (["--force-config", "--model.deter", "32"], "does not fit this config"),
    ],
)
def test_bad_input_in_a_real_process(reference_run, args, expected):
    before = tree_digest(reference_run)
    out = peg("train", "--preset", "debug", "--logdir", str(reference_run), *args)
    assert out.returncode == 2
    _one_clear_line(out.stderr, expected, args)
    assert tree_digest(reference_run) == before
    TALLY["bad inputs"] += 1


def test_missing_extra_is_one_line(tmp_path, capsys, monkeypatch):
    """No registered env needs a missing extra yet: point one at a module that is not there."""
    info = registry.ENV_SPECS["pointmaze"]
    fake = dataclasses.replace(info, entry_point="peg_not_installed_extra:Env", extra="mujoco")
    monkeypatch.setitem(registry.ENV_SPECS, "pointmaze", fake)
    with pytest.raises(MissingExtraError, match=r"pip install 'peg\[mujoco\]'"):
        registry.make_env("pointmaze")
    logdir = tmp_path / "run"
    assert main(["train", "--preset", "debug", "--logdir", str(logdir)]) == 2
    err = capsys.readouterr().err
    _one_clear_line(err, "env 'pointmaze' needs the 'mujoco' extra", "missing extra")
    assert not logdir.exists(), "nothing is written before the env is made"
    TALLY["bad inputs"] += 1

"""Fixtures of the fault-injection suite and its tally (see faultkit.py)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
from faultkit import TALLY, peg, train_args


@pytest.fixture(scope="session")
def reference_run(tmp_path_factory) -> Path:
    """One uninterrupted debug run (`train_args`) that tests compare against or copy; never
    modified."""
    logdir = tmp_path_factory.mktemp("reference") / "run"
    out = peg(*train_args(logdir))
    assert out.returncode == 0, out.stderr
    return logdir


@pytest.fixture
def copy_of_reference(reference_run, tmp_path) -> Path:
    target = tmp_path / "run"
    shutil.copytree(reference_run, target)
    return target


def pytest_terminal_summary(terminalreporter) -> None:
    if not TALLY:
        return
    terminalreporter.write_line(f"fault-injection tally: {json.dumps(dict(sorted(TALLY.items())))}")
    path = os.environ.get("PEG_FAULT_REPORT")
    if path:
        Path(path).write_text(json.dumps(dict(sorted(TALLY.items())), indent=1) + "\n")

"""A run directory written by another revision of peg is refused in one line, untouched."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
import yaml

from peg.cli import main
from peg.run.rundir import REVISION, REVISIONS, load_saved_config
from peg.run.trainer import Trainer


def _digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture
def run(debug_cfg, tmp_path) -> tuple[Path, list[str]]:
    """A short real run (one batch of episodes, a checkpoint) and the command that resumes it."""
    debug_cfg.logdir, debug_cfg.steps = str(tmp_path / "run"), 100
    Trainer(debug_cfg).train()
    args = ["train", "--preset", "debug", "--steps", "100", "--no-progress"]
    return tmp_path / "run", [*args, "--logdir", str(tmp_path / "run")]


def _set_revision(logdir: Path, revision: object) -> None:
    """Rewrite config.yaml with another revision (None: without one, as older peg wrote it)."""
    path = logdir / "config.yaml"
    data = yaml.safe_load(path.read_text())
    data.pop("revision", None)
    if revision is not None:
        data = {"revision": revision, **data}
    path.write_text(yaml.safe_dump(data, sort_keys=False))


def _refused(args: list[str], logdir: Path, capsys) -> str:
    before = _digest(logdir)
    assert main(args) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("peg: error: "), lines
    assert _digest(logdir) == before
    return lines[0]


def test_a_run_of_older_code_is_refused_naming_what_changed(run, capsys):
    logdir, args = run
    assert main(args) == 0  # this peg's own run resumes (already finished: nothing to do)
    capsys.readouterr()
    _set_revision(logdir, None)  # as peg wrote config.yaml before revisions existed
    for extra in ([], ["--force-config"]):
        line = _refused([*args, *extra], logdir, capsys)
        assert f"written by an older peg (revision 1, this is revision {REVISION}" in line
        assert f"{REVISIONS[2]}; {REVISIONS[3]}" in line and "train in a new logdir" in line
    # Revision 2's runs trained with the reward of the state reached: refused, naming the change.
    assert REVISION == 3 and "reward/value alignment" in REVISIONS[3]
    _set_revision(logdir, 2)
    line = _refused(args, logdir, capsys)
    assert "(revision 2, this is revision 3: " + REVISIONS[3] + ")" in line
    assert REVISIONS[2] not in line
    # Reading it stays possible (peg eval, reports): only continuing it is refused.
    assert load_saved_config(logdir) is not None


def test_a_run_of_newer_code_or_a_bad_revision_is_refused(run, capsys):
    logdir, args = run
    assert yaml.safe_load((logdir / "config.yaml").read_text())["revision"] == REVISION
    _set_revision(logdir, REVISION + 1)
    assert "written by a newer peg" in _refused(args, logdir, capsys)
    for bad in ("two", 0, True):
        _set_revision(logdir, bad)
        for cmd in (args, ["eval", "--logdir", str(logdir)]):
            assert "is not a valid peg config (revision is" in _refused(cmd, logdir, capsys)

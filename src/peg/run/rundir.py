"""The run directory: its config.yaml and the checks that a resumed run is the same run, written
by the same revision of peg."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import yaml

from peg import config as config_lib
from peg.config import Config
from peg.errors import ConfigError, PegError, RunDirError

REVISION = 3
"""What a run directory's episodes and checkpoints mean, saved in config.yaml as `revision`: it
goes up when a change leaves those of older runs unfit to continue under the new code (a run
directory without it is revision 1). REVISIONS says what each one changed."""
REVISIONS = {
    2: "issue 22 changed the Point Maze's motion and action scaling, the ensemble's input, the "
    "initialisation, precision and weight decay, the hand-over test, the replay windows and "
    "when the updates run",
    3: "the agent took the original's reward/value alignment (each imagined state's own "
    "reward), D's training pairs, GRU bias and LayerNorm epsilon, straight-through action clip, "
    "slow-critic schedule, raw state encoder input, training goals embedded after the "
    "world-model step and uniform-only pretraining (1 + 100 updates)",
}
REVISION_KEY = "revision"


def _read_saved(logdir: Path) -> tuple[Path, Any] | None:
    """(path, parsed YAML) of a run directory's config.yaml, or None for a new run."""
    path = Path(logdir) / "config.yaml"
    if not path.exists():
        return None
    try:
        return path, yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        raise _invalid(path, e) from e


def _invalid(path: Path, e: Exception) -> RunDirError:
    msg = str(e).splitlines()[0]
    return RunDirError(f"{path} is not a valid peg config ({msg}); fix or move it away")


def _revision(path: Path, data: dict[str, Any]) -> int:
    """The revision a parsed config.yaml names (1 where it names none, as older peg wrote it)."""
    revision = data.get(REVISION_KEY, 1)
    if not isinstance(revision, int) or isinstance(revision, bool) or revision < 1:
        raise _invalid(path, ConfigError(f"revision is {revision!r}, expected an integer >= 1"))
    return revision


def _parse(path: Path, data: Any) -> Config:
    if isinstance(data, dict):
        _revision(path, data)
        data = {k: v for k, v in data.items() if k != REVISION_KEY}
    try:
        cfg = config_lib.from_dict(data)
        config_lib.validate(cfg)
        return cfg
    except (TypeError, PegError) as e:
        raise _invalid(path, e) from e


def load_saved_config(logdir: Path) -> Config | None:
    """The config saved in a run directory, or None for a new run (of any revision: reading
    an older run's config, e.g. for `peg eval`, is allowed)."""
    saved = _read_saved(logdir)
    return None if saved is None else _parse(*saved)


def _check_revision(path: Path, data: Any) -> None:
    """Refuse, in one line, to continue a run directory (its config.yaml at `path`, parsed as
    `data`) that another revision of peg wrote; a config that is not a mapping is left to
    `load_saved_config` to report."""
    if not isinstance(data, dict):
        return
    revision = _revision(path, data)
    if revision == REVISION:
        return
    logdir = str(path.parent)
    if revision > REVISION:
        raise RunDirError(
            f"run directory {logdir!r} was written by a newer peg (revision {revision}, this is "
            f"revision {REVISION}); continue it with that peg, or train in a new logdir"
        )
    changes = "; ".join(REVISIONS[r] for r in range(revision + 1, REVISION + 1))
    raise RunDirError(
        f"run directory {logdir!r} was written by an older peg (revision {revision}, this is "
        f"revision {REVISION}: {changes}); its episodes and checkpoints cannot continue under "
        "this code: train in a new logdir, or finish it with the peg that started it"
    )


def check_writable(logdir: Path) -> None:
    if logdir.exists() and not logdir.is_dir():
        raise RunDirError(f"logdir {str(logdir)!r} exists and is not a directory")
    parent = logdir
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise RunDirError(f"logdir {str(logdir)!r} is inside {str(parent)!r}, which is a file")
    # A real probe: permission bits say nothing for root or for read-only file systems.
    try:
        fd, probe = tempfile.mkstemp(prefix=".peg-write-probe-", dir=parent)
    except OSError as e:
        raise RunDirError(f"logdir {str(logdir)!r} is not writable ({e.strerror})") from e
    os.close(fd)
    os.unlink(probe)


def check_run_dir(logdir: Path, cfg: Config) -> bool:
    """Check that `logdir` can hold a run of `cfg`, without writing to it. True when resuming.

    A resumed run must have been written by this REVISION of peg (`--force-config` does not
    change that) and have the same config (except fields in RESUMABLE_CHANGES) unless
    `cfg.force_config`.
    """
    logdir = Path(logdir)
    check_writable(logdir)
    found = _read_saved(logdir)
    if found is None:
        return False
    _check_revision(*found)
    saved = _parse(*found)
    if not cfg.force_config:
        changed = {
            k: v
            for k, v in config_lib.diff(saved, cfg).items()
            if k not in config_lib.RESUMABLE_CHANGES
        }
        if changed:
            name, (old, new) = next(iter(changed.items()))
            more = f" (and {len(changed) - 1} more)" if len(changed) > 1 else ""
            raise ConfigError(
                f"config of {str(logdir)!r} differs: {name} was {old!r}, now {new!r}{more}; "
                "use the same arguments to resume, or --force-config to override"
            )
    return True


def write_config(logdir: Path, cfg: Config) -> None:
    """Write (or replace) `logdir/config.yaml` atomically, with this peg's REVISION."""
    logdir = Path(logdir)
    logdir.mkdir(parents=True, exist_ok=True)
    path = logdir / "config.yaml"
    tmp = path.with_name("config.yaml.tmp")
    data = {REVISION_KEY: REVISION, **config_lib.to_dict(cfg)}
    tmp.write_text(yaml.safe_dump(data, sort_keys=False))
    os.replace(tmp, path)


def prepare_run_dir(logdir: Path, cfg: Config) -> bool:
    """`check_run_dir`, then `write_config`. Returns True when resuming."""
    resuming = check_run_dir(logdir, cfg)
    write_config(logdir, cfg)
    return resuming

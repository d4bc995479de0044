"""The run directory: its config.yaml and the check that a resumed run is the same run."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import yaml

from peg import config as config_lib
from peg.config import Config
from peg.errors import ConfigError, PegError, RunDirError


def load_saved_config(logdir: Path) -> Config | None:
    """The config saved in a run directory, or None for a new run."""
    path = Path(logdir) / "config.yaml"
    if not path.exists():
        return None
    try:
        data = yaml.safe_load(path.read_text())
        cfg = config_lib.from_dict(data)
        config_lib.validate(cfg)
        return cfg
    except (OSError, UnicodeDecodeError, yaml.YAMLError, TypeError, PegError) as e:
        msg = str(e).splitlines()[0]
        raise RunDirError(f"{path} is not a valid peg config ({msg}); fix or move it away") from e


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

    A resumed run must have the same config (except fields in RESUMABLE_CHANGES) unless
    `cfg.force_config`.
    """
    logdir = Path(logdir)
    check_writable(logdir)
    saved = load_saved_config(logdir)
    if saved is not None and not cfg.force_config:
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
    return saved is not None


def write_config(logdir: Path, cfg: Config) -> None:
    """Write (or replace) `logdir/config.yaml` atomically."""
    logdir = Path(logdir)
    logdir.mkdir(parents=True, exist_ok=True)
    path = logdir / "config.yaml"
    tmp = path.with_name("config.yaml.tmp")
    tmp.write_text(yaml.safe_dump(config_lib.to_dict(cfg), sort_keys=False))
    os.replace(tmp, path)


def prepare_run_dir(logdir: Path, cfg: Config) -> bool:
    """`check_run_dir`, then `write_config`. Returns True when resuming."""
    resuming = check_run_dir(logdir, cfg)
    write_config(logdir, cfg)
    return resuming

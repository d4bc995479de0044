"""The run directory: its config.yaml and the checks that a resumed run is the same run, written
by the same revision of peg."""

from __future__ import annotations

import fcntl
import logging
import os
import struct
import sys
import tempfile
from pathlib import Path
from typing import Any

import yaml

from peg import config as config_lib
from peg.config import Config
from peg.errors import ConfigError, PegError, RunDirError, WriteError

log = logging.getLogger(__name__)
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
HEADER = "# peg run config; written by peg train, closed by the line below the last field\n"
FOOTER = "# end of peg run config\n"
"""config.yaml opens with HEADER and closes with FOOTER: a file with the first line and not the
last was cut short (damage, not an edit). One with neither is the legacy format (written before
these lines existed): it is checked against the checkpoint's copy and rewritten."""
LOCK_NAME = "train.lock"


class DamagedConfigError(RunDirError):
    """config.yaml was cut short (it has HEADER but not FOOTER)."""


def _read_saved(logdir: Path) -> tuple[Path, Any, bool] | None:
    """(path, parsed YAML, legacy format) of a run directory's config.yaml, or None for a new
    run. Raises DamagedConfigError for a config.yaml that was cut short."""
    path = Path(logdir) / "config.yaml"
    if not path.exists():
        return None
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise _invalid(path, e) from e
    if text.startswith(HEADER) and not text.endswith(FOOTER):
        raise DamagedConfigError(f"{path} was cut short (no closing line {FOOTER.strip()!r})")
    try:
        return path, yaml.safe_load(text), not text.startswith(HEADER)
    except yaml.YAMLError as e:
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
    an older run's config, e.g. for `peg eval`, is allowed). Where config.yaml was cut short,
    the newest checkpoint's copy, with a warning (`peg train` rebuilds the file)."""
    try:
        saved = _read_saved(logdir)
    except DamagedConfigError as e:
        from peg.run.checkpoint import Checkpointer

        state = Checkpointer(Path(logdir) / "checkpoints").load_latest(map_location="cpu")
        copy = None if state is None else checkpoint_config(state)
        if copy is None:
            raise RunDirError(f"{e}, and no checkpoint holds a copy of the config") from e
        log.warning("%s; using the checkpoint's copy (peg train rebuilds it)", e)
        return copy
    return None if saved is None else _parse(saved[0], saved[1])


def checkpoint_config(state: dict[str, Any]) -> Config | None:
    """The copy of the config a checkpoint holds (None in checkpoints written before copies)."""
    copy = state.get("config")
    return None if copy is None else config_lib.from_dict(copy)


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


def check_writable(logdir: Path, what: str = "logdir") -> None:
    """Refuse, without writing, a directory (`what` names it) that cannot be created or
    written: a file, inside a file, read-only, not permitted."""
    logdir = Path(logdir)
    if logdir.exists() and not logdir.is_dir():
        raise RunDirError(f"{what} {str(logdir)!r} exists and is not a directory")
    parent = logdir
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise RunDirError(f"{what} {str(logdir)!r} is inside {str(parent)!r}, which is a file")
    # A real probe: permission bits say nothing for root or for read-only file systems.
    try:
        fd, probe = tempfile.mkstemp(prefix=".peg-write-probe-", dir=parent)
    except OSError as e:
        raise RunDirError(f"{what} {str(logdir)!r} is not writable ({e.strerror})") from e
    os.close(fd)
    os.unlink(probe)


def _inside_a_run(logdir: Path) -> Path | None:
    """The run directory that `logdir` would lie inside (e.g. RUN/replay), if any."""
    for parent in Path(logdir).resolve().parents:
        if (parent / "config.yaml").is_file() and (parent / "replay").is_dir():
            return parent
    return None


def _changes(a: Config, b: Config) -> dict[str, tuple[Any, Any]]:
    """The fields that differ between `a` and `b`, but for RESUMABLE_CHANGES."""
    return {k: v for k, v in config_lib.diff(a, b).items() if k not in config_lib.RESUMABLE_CHANGES}


def _check_same(logdir: Path, saved: Config, cfg: Config) -> None:
    """Refuse a config that differs from the saved one (but for RESUMABLE_CHANGES), unless
    `cfg.force_config`."""
    if cfg.force_config:
        return
    from peg.run.env_config import GYM_RESOLVED

    changed = _changes(saved, cfg)
    if changed:
        # A field the run fixed when it started follows from the flags: name a flag first.
        resolved = {f"gym.{name}" for name in GYM_RESOLVED}
        name = min(changed, key=lambda k: k in resolved)
        old, new = changed[name]
        more = f" (and {len(changed) - 1} more)" if len(changed) > 1 else ""
        raise ConfigError(
            f"config of {str(logdir)!r} differs: {name} was {_short(old)}, now {_short(new)}"
            f"{more}; use the same arguments to resume, or --force-config to override"
        )


def _short(value: Any, most: int = 4) -> str:
    """``repr(value)``, a sequence of more than `most` items cut to its first ones and its
    length (a gym run's evaluation goals and bounds are long)."""
    if isinstance(value, tuple | list) and len(value) > most:
        head = ", ".join(repr(v) for v in value[:most])
        return f"[{head}, ... {len(value)} values]"
    return repr(value)


def check_run_dir(logdir: Path, cfg: Config) -> bool:
    """Check that `logdir` can hold a run of `cfg`, without writing to it. True when resuming.

    A resumed run must have been written by this REVISION of peg (`--force-config` does not
    change that) and have the same config (except fields in RESUMABLE_CHANGES) unless
    `cfg.force_config`. A config.yaml that was cut short, or of the legacy format, is compared
    later, once the checkpoint's copy is loaded (`settle_config`).
    """
    logdir = Path(logdir)
    check_writable(logdir)
    outer = _inside_a_run(logdir)
    if outer is not None:
        raise RunDirError(
            f"logdir {str(logdir)!r} is inside the run directory {str(outer)!r}; "
            "choose a logdir outside it"
        )
    try:
        found = _read_saved(logdir)
    except DamagedConfigError:
        return True
    if found is None:
        return False
    path, data, legacy = found
    _check_revision(path, data)
    saved = _parse(path, data)
    if not legacy:  # a legacy one is checked against the checkpoint's copy first
        _check_same(logdir, saved, cfg)
    return True


def settle_config(logdir: Path, cfg: Config, copy: Config | None) -> None:
    """Write config.yaml for a run of `cfg` that passed `check_run_dir` and whose checkpoint
    (if any) is restored, with `copy` the checkpoint's copy of the config.

    A config.yaml that was cut short, or a legacy one that disagrees with `copy`, is damage:
    `cfg` is compared with `copy` instead, and the file is kept aside as ``config.yaml.corrupt``
    before the new one is written (a legacy config.yaml that agrees is simply rewritten)."""
    logdir = Path(logdir)
    path = logdir / "config.yaml"
    damage = None
    try:
        found = _read_saved(logdir)
    except DamagedConfigError as e:
        damage = str(e)
    else:
        if found is not None and found[2]:
            legacy = _parse(found[0], found[1])
            changed = {} if copy is None else _changes(copy, legacy)
            if changed:
                name, (old, new) = next(iter(changed.items()))
                damage = f"{path} disagrees with its checkpoint ({name} is {new!r}, was {old!r})"
            else:
                _check_same(logdir, legacy, cfg)
    if damage is not None:
        if copy is not None:
            _check_same(logdir, copy, cfg)
        from peg.run.checkpoint import keep_aside

        try:
            kept = keep_aside(path, ".corrupt")
        except OSError as e:
            raise WriteError(f"could not set {path} aside ({e.strerror or e})") from e
        source = (
            "the checkpoint's copy" if copy is not None else "this command (no checkpoint copy)"
        )
        log.warning(
            "%s; kept as %s, config.yaml rebuilt, checked against %s", damage, kept.name, source
        )
    write_config(logdir, cfg)


def write_config(logdir: Path, cfg: Config) -> None:
    """Write (or replace) `logdir/config.yaml` atomically (temp file, fsync, rename), with this
    peg's REVISION, between HEADER and FOOTER."""
    path = Path(logdir) / "config.yaml"
    data = {REVISION_KEY: REVISION, **config_lib.to_dict(cfg)}
    write_text_atomic(
        path,
        HEADER + yaml.safe_dump(data, sort_keys=False) + FOOTER,
        "nothing else was changed; free space and rerun the same command",
    )


def write_text_atomic(path: Path, text: str, intact: str) -> None:
    """Replace `path` by `text` atomically (its folder made if missing; temp file, fsync,
    rename). An OS error (disk full, read-only, ...) becomes a one-line `WriteError` naming the
    path and `intact`: what is unharmed and what to do."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise WriteError(f"could not write {path} ({e.strerror or e}); {intact}") from e


_FLOCK = "hhqqi4x"
"""Linux's struct flock: l_type, l_whence, l_start, l_len, l_pid (and padding)."""


def lock_holder(logdir: Path) -> int | None:
    """The pid of the process holding `logdir`'s run lock (a live `peg train`), else None.

    Only asks the OS (F_GETLK), so it never takes the lock, not even for an instant, and never
    writes; a pid left in the file by a trainer that has ended is not a holder. Linux only (the
    layout of struct flock differs elsewhere); a holder in another pid namespace shows as pid 0."""
    if sys.platform != "linux":
        raise PegError(f"lock_holder reads Linux's struct flock; this is {sys.platform}")
    try:
        fd = os.open(Path(logdir) / LOCK_NAME, os.O_RDONLY)
    except FileNotFoundError:
        return None
    try:
        query = struct.pack(_FLOCK, fcntl.F_WRLCK, os.SEEK_SET, 0, 0, 0)
        l_type, *_, pid = struct.unpack(_FLOCK, fcntl.fcntl(fd, fcntl.F_GETLK, query))
    finally:
        os.close(fd)
    return None if l_type == fcntl.F_UNLCK else pid


class RunLock:
    """An exclusive lock on a run directory for the life of a training: a POSIX record lock on
    `LOCK_NAME`, which the OS drops when the process ends (a killed run leaves no stale lock).
    The file holds the pid of the last holder. Readers (eval, figures, report) take no lock."""

    def __init__(self, logdir: Path) -> None:
        logdir = Path(logdir)
        self.path = logdir / LOCK_NAME
        try:
            logdir.mkdir(parents=True, exist_ok=True)
            self._fd: int | None = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise WriteError(f"could not create {self.path} ({e.strerror or e})") from e
        try:
            fcntl.lockf(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            holder = os.pread(self._fd, 32, 0).decode(errors="replace").strip() or "unknown"
            self.release()
            raise RunDirError(
                f"run directory {str(logdir)!r} is in use by another peg train (pid {holder}); "
                "wait for it to end or stop it (peg eval, figures and report can read it meanwhile)"
            ) from e
        try:
            os.ftruncate(self._fd, 0)
            os.pwrite(self._fd, f"{os.getpid()}\n".encode(), 0)
        except OSError as e:
            self.release()
            raise WriteError(f"could not write {self.path} ({e.strerror or e})") from e

    def release(self) -> None:
        """Drop the lock (closing the file drops this process's locks on it)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

"""Episode replay store (in memory, optionally mirrored to one ``.npz`` file per episode).

Episode convention
------------------
An episode is a flat ``dict[str, np.ndarray]``; which keys are per-episode is decided by name:

* **Per-episode keys**: every key whose name starts with ``"goal"`` (``goal``, ``goal_image``,
  ``goal_id``, ...). Stored once per episode with any shape; ``sample`` returns them as
  ``(B, ...)``.
* **Per-step keys**: every other key. They share a leading time axis of ``L + 1`` rows: row
  ``t`` holds the observation at ``t`` and the action that led to it (``action[0]`` is zeros,
  ``is_first[0]`` is True). ``sample`` returns them as ``(B, T, ...)``.

Counting convention: an episode of ``L + 1`` rows has ``L`` *steps* (transitions).
``capacity_steps``, ``num_steps``, ``total_steps``, ``bytes_per_step`` and the ``{length}`` in
file names all count ``L``. Sampling windows count rows: ``sample(length=T)`` returns ``T``
consecutive rows, so an episode can be sampled when ``L + 1 >= T``. Every sampled window
starts a sequence of its own, as the original's replay: where the episodes have an ``is_first``
key, a window's first row has it set (the stored rows are unchanged), so the world model
starts the window from a fresh state and zeroes its first action.

dtypes: float64 arrays are stored as float32; every other dtype is kept as given (uint8 images
stay uint8, bool stays bool). Stored arrays are private copies marked read-only.

On disk
-------
With ``directory`` set, ``add`` writes ``directory/ep-{index:08d}-{L}.npz`` at once and
atomically (temp file ``<name>.tmp`` in the same directory, flush, ``os.fsync``,
``os.replace``). ``index`` is a global counter that is never reused. Eviction only drops
episodes from memory, never files. ``load`` rebuilds the memory contents from the files (the
newest that fit the capacity, exactly what the live store held), and derives the counters from
the file names, so a resumed run continues exactly; only the sampling RNG needs
``state_dict``/``load_state_dict``.
"""

from __future__ import annotations

import logging
import os
import re
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from peg import faults

__all__ = ["FIRST_KEY", "GOAL_PREFIX", "Replay", "is_per_episode_key"]

log = logging.getLogger(__name__)

GOAL_PREFIX = "goal"
"""Keys starting with this prefix are stored once per episode instead of once per step."""
FIRST_KEY = "is_first"
"""The per-step key set on the first row of every sampled window."""

_EP_RE = re.compile(r"^ep-(\d+)-(\d+)\.npz$")
_CORRUPT_RE = re.compile(r"^ep-(\d+)-(\d+)\.npz\.corrupt$")
_TMP_SUFFIX = ".tmp"
_ALLOWED_KINDS = "biufc"  # bool, signed/unsigned int, float, complex

Episode = dict[str, np.ndarray]
_Spec = dict[str, tuple[np.dtype, tuple[int, ...]]]


def is_per_episode_key(key: str) -> bool:
    """True when ``key`` is stored once per episode (it starts with :data:`GOAL_PREFIX`)."""
    return key.startswith(GOAL_PREFIX)


def _fsync_dir(directory: Path) -> None:
    """Best effort: make a rename inside ``directory`` durable."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _non_finite(ep: Episode) -> str | None:
    """The first float key of an episode holding a NaN or an infinity, if any."""
    return next(
        (k for k, a in ep.items() if a.dtype.kind == "f" and not np.isfinite(a).all()), None
    )


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as f:
        return {key: f[key] for key in f.files}


class Replay:
    """Episode store with uniform sampling over fixed-length windows.

    Args:
        capacity_steps: most steps (transitions, ``L`` per episode) held in memory; the oldest
            episodes are evicted beyond it, but the newest episode is always kept.
        directory: if set, every added episode is also written there (see module docstring).
        seed: seed of the default sampling RNG.
    """

    def __init__(self, capacity_steps: int, directory: Path | None = None, seed: int = 0) -> None:
        if int(capacity_steps) < 1:
            raise ValueError(f"capacity_steps must be >= 1, got {capacity_steps}")
        self._capacity = int(capacity_steps)
        self._directory = None if directory is None else Path(directory)
        self._rng = np.random.default_rng(seed)
        self._spec: _Spec | None = None
        self._clear_store()
        self._total_episodes = 0
        self._total_steps = 0
        self._next_index = 0
        if self._directory is not None:
            self._directory.mkdir(parents=True, exist_ok=True)
            # Never overwrite files of an earlier run, even if ``load`` is not called.
            max_index, _ = self._scan_counters()
            self._next_index = max_index + 1

    # ----------------------------------------------------------------- storage internals
    def _clear_store(self) -> None:
        # Positions [head, len(_eps)) are live; earlier slots are None until compaction.
        self._eps: list[Episode | None] = []
        self._indices: list[int] = []
        self._lengths: list[int] = []  # L per episode
        self._ep_bytes: list[int] = []
        self._rows = np.zeros(1024, dtype=np.int64)  # L + 1 per position
        self._head = 0
        self._num_steps = 0
        self._num_bytes = 0
        self._version = 0
        self._cache: tuple[Any, ...] | None = None

    def _append(self, index: int, ep: Episode, length: int) -> None:
        tail = len(self._eps)
        if tail == len(self._rows):
            if self._head * 2 >= tail:  # compact: drop the evicted prefix
                h = self._head
                del self._eps[:h], self._indices[:h], self._lengths[:h], self._ep_bytes[:h]
                self._rows[: tail - h] = self._rows[h:tail]
                self._head = 0
                tail -= h
            else:
                grown = np.zeros(2 * len(self._rows), dtype=np.int64)
                grown[:tail] = self._rows[:tail]
                self._rows = grown
        nbytes = sum(a.nbytes for a in ep.values())
        self._eps.append(ep)
        self._indices.append(index)
        self._lengths.append(length)
        self._ep_bytes.append(nbytes)
        self._rows[tail] = length + 1
        self._num_steps += length
        self._num_bytes += nbytes
        self._version += 1

    def _evict(self) -> None:
        while self._num_steps > self._capacity and self.num_episodes > 1:
            h = self._head
            self._num_steps -= self._lengths[h]
            self._num_bytes -= self._ep_bytes[h]
            self._eps[h] = None
            self._head = h + 1
            self._version += 1

    def _prepare(
        self, episode: Mapping[str, Any], expected: _Spec | None, copy: bool = True
    ) -> tuple[Episode, int, _Spec]:
        """Validate and normalise one episode; returns (arrays, L, spec)."""
        if not isinstance(episode, Mapping) or not episode:
            raise ValueError("an episode must be a non-empty dict of arrays")
        ep: Episode = {}
        spec: _Spec = {}
        rows: int | None = None
        first_step_key = None
        for key, value in episode.items():
            if not isinstance(key, str) or not key:
                raise ValueError(f"episode keys must be non-empty strings, got {key!r}")
            arr = np.asarray(value)
            if arr.dtype.kind not in _ALLOWED_KINDS:
                raise ValueError(f"episode key {key!r} has unsupported dtype {arr.dtype}")
            dtype = np.dtype(np.float32) if arr.dtype == np.float64 else arr.dtype
            if copy or dtype != arr.dtype:
                arr = np.array(arr, dtype=dtype, order="C", copy=True)
            else:
                arr = np.ascontiguousarray(arr)
            arr.flags.writeable = False
            if is_per_episode_key(key):
                spec[key] = (arr.dtype, arr.shape)
            else:
                if arr.ndim == 0:
                    raise ValueError(
                        f"per-step key {key!r} needs a leading time axis (keys starting with "
                        f"{GOAL_PREFIX!r} are the per-episode ones)"
                    )
                if rows is None:
                    rows, first_step_key = len(arr), key
                elif len(arr) != rows:
                    raise ValueError(
                        f"per-step keys disagree on the time axis: {first_step_key!r} has "
                        f"{rows} rows, {key!r} has {len(arr)}"
                    )
                spec[key] = (arr.dtype, arr.shape[1:])
            ep[key] = arr
        if rows is None:
            raise ValueError(f"episode has no per-step keys (only {sorted(ep)})")
        if rows < 2:
            raise ValueError(f"an episode needs at least 2 rows (one transition), got {rows}")
        if expected is not None:
            if spec.keys() != expected.keys():
                missing = sorted(expected.keys() - spec.keys())
                extra = sorted(spec.keys() - expected.keys())
                raise ValueError(
                    f"episode keys {sorted(spec)} differ from the replay's keys "
                    f"{sorted(expected)}: missing {missing}, unexpected {extra}"
                )
            for key, (dtype, shape) in spec.items():
                if (dtype, shape) != expected[key]:
                    want_dtype, want_shape = expected[key]
                    what = "shape" if is_per_episode_key(key) else "per-step shape"
                    raise ValueError(
                        f"episode key {key!r} has dtype {dtype} and {what} {shape}, the replay "
                        f"holds dtype {want_dtype} and {what} {want_shape}"
                    )
        return ep, rows - 1, spec

    def _write(self, index: int, length: int, ep: Episode) -> None:
        assert self._directory is not None
        final = self._directory / f"ep-{index:08d}-{length}.npz"
        tmp = final.with_name(final.name + _TMP_SUFFIX)
        try:
            with open(tmp, "wb") as f:
                # Same layout as np.savez_compressed, without its keyword-name collisions.
                with zipfile.ZipFile(
                    f, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1, allowZip64=True
                ) as zf:
                    for key, arr in ep.items():
                        with zf.open(key + ".npy", "w", force_zip64=True) as member:
                            np.lib.format.write_array(member, arr, allow_pickle=False)
                f.flush()
                os.fsync(f.fileno())
            faults.point("episode-write")
            os.replace(tmp, final)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        _fsync_dir(self._directory)

    def _scan(self) -> tuple[list[tuple[int, int, Path]], int, int]:
        """(episode files sorted by index, max index seen or -1, steps named on disk)."""
        assert self._directory is not None
        files: list[tuple[int, int, Path]] = []
        max_index, steps = -1, 0
        for path in self._directory.iterdir():
            m = _EP_RE.match(path.name)
            if m:
                files.append((int(m[1]), int(m[2]), path))
            else:
                m = _CORRUPT_RE.match(path.name)
            if m:
                max_index = max(max_index, int(m[1]))
                steps += int(m[2])
        files.sort()
        return files, max_index, steps

    def _scan_counters(self) -> tuple[int, int]:
        _, max_index, steps = self._scan()
        return max_index, steps

    # ----------------------------------------------------------------------- public API
    def add(self, episode: Mapping[str, Any]) -> None:
        """Append one episode (see the module docstring for the dict convention).

        The arrays are copied. Raises ValueError when the episode is malformed or its keys,
        dtypes or shapes differ from those of the first episode.
        """
        ep, length, spec = self._prepare(episode, self._spec, copy=True)
        index = self._next_index
        if self._directory is not None:
            self._write(index, length, ep)
        self._spec = spec if self._spec is None else self._spec
        self._next_index = index + 1
        self._total_episodes += 1
        self._total_steps += length
        self._append(index, ep, length)
        self._evict()

    def load(self, set_aside_damaged: bool = False) -> int:
        """Rebuild the memory contents from ``directory``; returns the episodes now held.

        Holds the newest episode files that fit ``capacity_steps`` (as the live store did),
        in index order, reusing episodes already in memory instead of reading them twice.
        Corrupt files are skipped with a warning and renamed to ``*.corrupt``; leftover temp
        files are removed. Counters become at least what the file names imply and the next
        index follows the largest index seen. Raises ValueError if a readable file holds keys,
        dtypes or shapes different from the others (the replay is then left unchanged); with
        `set_aside_damaged`, such files (keys, dtypes or shapes unlike most of those read) and
        files holding NaN or infinite values are skipped and renamed to ``*.corrupt`` instead.
        """
        if self._directory is None:
            raise ValueError("Replay.load needs a directory")
        for path in self._directory.iterdir():
            if path.name.startswith("ep-") and path.name.endswith(_TMP_SUFFIX):
                log.info("removing leftover temp file %s", path)
                path.unlink(missing_ok=True)
        files, max_index, disk_steps = self._scan()
        held = {
            self._indices[i]: (self._eps[i], self._lengths[i])
            for i in range(self._head, len(self._eps))
        }
        spec = self._spec
        chosen: list[tuple[int, Episode, int, _Spec | None, Path]] = []
        steps = 0
        for index, length, path in reversed(files):
            if chosen and steps + length > self._capacity:
                break
            if index in held:
                ep, got = held[index]
                ep_spec = self._spec
            else:
                try:
                    raw = _read_npz(path)
                except Exception as exc:
                    self._quarantine(path, f"unreadable ({type(exc).__name__}: {exc})")
                    continue
                try:
                    ep, got, ep_spec = self._prepare(
                        raw, None if set_aside_damaged else spec, copy=False
                    )
                except ValueError as exc:
                    if not set_aside_damaged:
                        raise ValueError(f"episode file {path}: {exc}") from exc
                    self._quarantine(path, str(exc))
                    continue
                if got != length:
                    self._quarantine(path, f"holds {got} steps but its name says {length}")
                    continue
                if set_aside_damaged and (bad := _non_finite(ep)):
                    self._quarantine(path, f"{bad!r} holds NaN or infinite values")
                    continue
                spec = ep_spec if spec is None else spec
            chosen.append((index, ep, got, ep_spec, path))
            steps += got
        if set_aside_damaged and chosen:
            specs = [c[3] for c in chosen]
            spec = self._spec or max(specs, key=specs.count)
            for c in chosen:
                if c[3] != spec:
                    self._quarantine(c[4], "its keys, dtypes or shapes differ from the others'")
            chosen = [c for c in chosen if c[3] == spec]
        chosen.reverse()
        self._clear_store()
        self._spec = spec
        for index, ep, length, _, _ in chosen:
            self._append(index, ep, length)
        self._evict()  # no-op by construction
        self._next_index = max(self._next_index, max_index + 1)
        self._total_episodes = max(self._total_episodes, max_index + 1)
        self._total_steps = max(self._total_steps, disk_steps)
        return self.num_episodes

    def _quarantine(self, path: Path, why: str) -> None:
        target = path.with_name(path.name + ".corrupt")
        log.warning("skipping corrupt episode file %s: %s; renamed to %s", path, why, target.name)
        try:
            os.replace(path, target)
        except OSError as exc:  # pragma: no cover - e.g. read-only directory
            log.warning("could not rename %s: %s", path, exc)

    def sample(
        self,
        batch: int,
        length: int,
        rng: np.random.Generator | None = None,
        recent: int | None = None,
    ) -> dict[str, np.ndarray]:
        """Sample ``batch`` windows of ``length`` consecutive rows, each inside one episode.

        Every valid window (episode, start row) among the candidate episodes is equally
        likely; episodes with fewer than ``length`` rows are skipped. ``recent=K`` restricts
        the candidates to the K most recent stored episodes. ``rng`` defaults to the replay's
        own generator. Returns fresh arrays: per-step keys ``(batch, length, ...)``,
        per-episode keys ``(batch, ...)``; ``is_first[:, 0]`` is True (module docstring).
        """
        if batch < 1 or length < 1:
            raise ValueError(f"batch and length must be >= 1, got batch={batch}, length={length}")
        if recent is not None and recent < 1:
            raise ValueError(f"recent must be >= 1 or None, got {recent}")
        n = self.num_episodes
        if n == 0 or self._spec is None:
            raise ValueError("cannot sample from an empty replay")
        k = n if recent is None else min(int(recent), n)
        tail = len(self._eps)
        first = tail - k
        key = (self._version, length, k)
        if self._cache is not None and self._cache[0] == key:
            cum = self._cache[1]
        else:
            windows = np.maximum(self._rows[first:tail] - (length - 1), 0)
            cum = np.zeros(k + 1, dtype=np.int64)
            np.cumsum(windows, out=cum[1:])
            self._cache = (key, cum)
        total = int(cum[-1])
        if total == 0:
            longest = int(self._rows[first:tail].max())
            scope = f"the {k} most recent" if recent is not None else f"the {k} stored"
            raise ValueError(
                f"no episode among {scope} episodes has {length} rows to sample "
                f"(longest has {longest} rows, i.e. {longest - 1} steps)"
            )
        gen = self._rng if rng is None else rng
        draws = gen.integers(0, total, size=batch)
        pos = np.searchsorted(cum, draws, side="right") - 1
        starts = (draws - cum[pos]).tolist()
        positions = (pos + first).tolist()

        out: dict[str, np.ndarray] = {}
        step_keys, ep_keys = [], []
        for name, (dtype, shape) in self._spec.items():
            if is_per_episode_key(name):
                out[name] = np.empty((batch, *shape), dtype=dtype)
                ep_keys.append(name)
            else:
                out[name] = np.empty((batch, length, *shape), dtype=dtype)
                step_keys.append(name)
        eps = self._eps
        for b in range(batch):
            ep = eps[positions[b]]
            assert ep is not None
            s = starts[b]
            e = s + length
            for name in step_keys:
                out[name][b] = ep[name][s:e]
            for name in ep_keys:
                out[name][b] = ep[name]
        if FIRST_KEY in out:
            out[FIRST_KEY][:, 0] = True
        return out

    def episodes(self, last: int | None = None) -> Iterator[Episode]:
        """Iterate over stored episodes, oldest first (only the ``last`` newest if given).

        Yields shallow dicts of the stored, read-only arrays (copy before modifying).
        """
        tail = len(self._eps)
        start = self._head if last is None else max(self._head, tail - max(int(last), 0))
        for ep in self._eps[start:tail]:
            assert ep is not None
            yield dict(ep)

    def bytes_per_step(self) -> float:
        """Stored array bytes (per-episode keys included once) per stored step; 0 if empty."""
        return self._num_bytes / self._num_steps if self._num_steps else 0.0

    def state_dict(self) -> dict[str, Any]:
        """What the files cannot tell: the sampling RNG (plus the counters, for safety)."""
        return {
            "rng": self._rng.bit_generator.state,
            "total_episodes": self._total_episodes,
            "total_steps": self._total_steps,
            "next_index": self._next_index,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore the RNG; counters only ever grow (so a file index is never reused)."""
        self._rng.bit_generator.state = state["rng"]
        self._total_episodes = max(self._total_episodes, int(state["total_episodes"]))
        self._total_steps = max(self._total_steps, int(state["total_steps"]))
        self._next_index = max(self._next_index, int(state["next_index"]))

    # ----------------------------------------------------------------------- properties
    @property
    def capacity_steps(self) -> int:
        """Most steps held in memory (the newest episode is kept even if longer)."""
        return self._capacity

    @property
    def directory(self) -> Path | None:
        """Where episode files are written, or None."""
        return self._directory

    @property
    def num_episodes(self) -> int:
        """Episodes held in memory."""
        return len(self._eps) - self._head

    @property
    def num_steps(self) -> int:
        """Steps held in memory, counting ``L`` (transitions) per episode of ``L + 1`` rows."""
        return self._num_steps

    @property
    def total_episodes(self) -> int:
        """Episodes ever added, evicted ones included (restored by ``load``)."""
        return self._total_episodes

    @property
    def total_steps(self) -> int:
        """Steps ever added (``L`` per episode), evicted ones included."""
        return self._total_steps

    @property
    def next_index(self) -> int:
        """File index the next added episode gets."""
        return self._next_index

    @property
    def keys(self) -> dict[str, bool]:
        """Stored keys mapped to True when per-episode; empty before the first episode."""
        return {} if self._spec is None else {k: is_per_episode_key(k) for k in self._spec}

    def __len__(self) -> int:
        return self.num_episodes

    def __repr__(self) -> str:
        return (
            f"Replay(episodes={self.num_episodes}, steps={self.num_steps}/{self._capacity}, "
            f"total_episodes={self._total_episodes}, directory={self._directory})"
        )

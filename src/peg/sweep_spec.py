"""Sweep files: a base `peg train` command, a grid (or list of grids) over config fields, seeds.

A sweep file (YAML)::

    dir: runs/sweeps/novelty      # the sweep directory (default runs/sweeps/<file name>)
    base:                         # every trial's `peg train` fields
      env: pointmaze
      preset: [cpu]
      steps: 600000
    grid:                         # one mapping = the product of its lists; a list of
      - method: novelty           # mappings = the union of their products
        novelty.buffer_size: [1000, 10000]
      - method: [peg, mega]
    seeds: [0, 1, 2]              # or a count: 3 = seeds 0, 1, 2
    resources: {cpu: 1, gpu: 0}   # each trial's share of the Ray cluster

Keys are dotted config fields (`novelty.buffer_size` or `novelty.buffer-size`). A list value in
the grid is the values to sweep; a list-valued field (`preset`, `planner.init_mean`) takes a list
of lists. This module only reads and expands the file; `peg.sweep` runs it.
"""

from __future__ import annotations

import dataclasses
import itertools
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from peg import config as config_lib
from peg.errors import ConfigError, PegError

SPEC_KEYS = ("dir", "base", "grid", "seeds", "resources")
RESOURCE_KEYS = ("cpu", "gpu")
# Set by the sweep itself for every trial.
RESERVED_FIELDS = ("logdir", "seed", "progress")
_NAME_UNSAFE = re.compile(r"[^A-Za-z0-9._=,+-]")


@dataclass(frozen=True)
class Trial:
    """One run of a sweep: its grid cell (the swept fields) and seed."""

    name: str
    """Directory name under the sweep's trials/ (the cell's fields and the seed)."""
    cell: dict[str, Any]
    """The swept fields of this trial (dotted names, underscores)."""
    seed: int
    fields: dict[str, Any]
    """Every field passed to `peg train` except logdir: base, then cell, then seed."""

    def train_args(self, logdir: Path) -> list[str]:
        """The `peg train` arguments of this trial in run directory `logdir`."""
        flags = {**self.fields, "logdir": str(logdir), "progress": False}
        return [token for key, value in flags.items() for token in cli_tokens(key, value)]


@dataclass
class SweepSpec:
    """A parsed sweep file."""

    path: Path
    dir: Path
    base: dict[str, Any]
    grid: list[dict[str, list[Any]]]
    seeds: list[int]
    resources: dict[str, float] = field(default_factory=lambda: {"cpu": 1.0, "gpu": 0.0})

    def trials(self) -> list[Trial]:
        """Every (grid cell, seed) pair, in file order; names are unique."""
        trials: list[Trial] = []
        seen: dict[str, dict[str, Any]] = {}
        for block in self.grid:
            keys = list(block)
            for values in itertools.product(*(block[k] for k in keys)):
                cell = dict(zip(keys, values, strict=True))
                for seed in self.seeds:
                    name = trial_name(cell, seed)
                    if name in seen:
                        if seen[name] == {**cell, "seed": seed}:
                            continue  # the same cell listed twice runs once
                        raise ConfigError(f"{self.path}: two grid cells share the name {name!r}")
                    seen[name] = {**cell, "seed": seed}
                    fields = {**self.base, **cell, "seed": seed}
                    trials.append(Trial(name, cell, seed, fields))
        return trials


def cli_tokens(key: str, value: Any) -> list[str]:
    """One config field as `peg train` command-line tokens (tyro's spelling)."""
    *parents, name = key.split(".")
    flag = "--" + ".".join([*parents, name.replace("_", "-")])
    if isinstance(value, bool):
        negated = "--" + ".".join([*parents, "no-" + name.replace("_", "-")])
        return [flag if value else negated]
    if value is None:
        return [flag, "None"]
    if isinstance(value, list | tuple):
        return [flag, *(str(v) for v in value)] if value else []
    return [flag, str(value)]


def trial_name(cell: dict[str, Any], seed: int) -> str:
    """`key=value` pairs of the cell and the seed joined by `-`, safe as a directory name."""

    def show(value: Any) -> str:
        if isinstance(value, list | tuple):
            return ",".join(show(v) for v in value)
        return str(value)

    parts = [f"{key}={show(value)}" for key, value in cell.items()] + [f"seed={seed}"]
    return _NAME_UNSAFE.sub("_", "-".join(parts))


def config_fields() -> set[str]:
    """Every dotted field name of `Config`."""

    def walk(cls: type, prefix: str) -> set[str]:
        names = set()
        for f in dataclasses.fields(cls):
            default = f.default_factory() if callable(f.default_factory) else None
            if dataclasses.is_dataclass(default):
                names |= walk(type(default), f"{prefix}{f.name}.")
            else:
                names.add(prefix + f.name)
        return names

    return walk(config_lib.Config, "")


def _field_name(key: Any, where: str, known: set[str]) -> str:
    name = str(key).replace("-", "_")
    if name not in known:
        close = sorted(k for k in known if k.rsplit(".", 1)[-1] == name.rsplit(".", 1)[-1])
        hint = f" (did you mean {', '.join(close)}?)" if close else " (see peg train --help)"
        raise ConfigError(f"{where}: unknown config field {key!r}{hint}")
    if name in RESERVED_FIELDS:
        raise ConfigError(
            f"{where}: {key!r} is set by the sweep; valid choices: any config field except "
            f"{', '.join(RESERVED_FIELDS)} (seeds go in 'seeds')"
        )
    return name


def _seeds(value: Any, where: str) -> list[int]:
    if isinstance(value, int) and not isinstance(value, bool) and value > 0:
        return list(range(value))
    ok = isinstance(value, list) and value and all(isinstance(s, int) for s in value)
    if not ok or isinstance(value, bool) or len(set(value)) != len(value):
        raise ConfigError(
            f"{where}: seeds must be a positive count or a list of distinct integers, got {value!r}"
        )
    return list(value)


def _resources(value: Any, where: str) -> dict[str, float]:
    out = {"cpu": 1.0, "gpu": 0.0}
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: resources must be a mapping like {{cpu: 1, gpu: 0}}")
    for key, amount in value.items():
        if key not in RESOURCE_KEYS:
            raise ConfigError(
                f"{where}: unknown resource {key!r}; valid choices: {', '.join(RESOURCE_KEYS)}"
            )
        if isinstance(amount, bool) or not isinstance(amount, int | float) or amount < 0:
            raise ConfigError(f"{where}: resources.{key} must be a number >= 0, got {amount!r}")
        out[key] = float(amount)
    if out["cpu"] <= 0:
        raise ConfigError(f"{where}: resources.cpu must be > 0, got {out['cpu']}")
    return out


def load_spec(path: Path) -> SweepSpec:
    """Read and check a sweep file; every mistake is a PegError naming the bad key or value."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as e:
        raise PegError(f"cannot read sweep file {str(path)!r} ({e.strerror or e})") from e
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path} is not a text file, so not a sweep file ({e.reason})") from e
    except yaml.YAMLError as e:
        raise ConfigError(f"{path} is not valid YAML ({str(e).splitlines()[0]})") from e
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a sweep file is a mapping with keys {', '.join(SPEC_KEYS)}")
    unknown = [k for k in data if k not in SPEC_KEYS]
    if unknown:
        raise ConfigError(
            f"{path}: unknown key {unknown[0]!r}; valid choices: {', '.join(SPEC_KEYS)}"
        )
    known = config_fields()
    base_raw = data.get("base") or {}
    if not isinstance(base_raw, dict):
        raise ConfigError(f"{path}: base must be a mapping of config fields")
    base = {_field_name(k, f"{path}: base", known): v for k, v in base_raw.items()}
    grid_raw = data.get("grid") or [{}]
    blocks = grid_raw if isinstance(grid_raw, list) else [grid_raw]
    grid = []
    for i, block in enumerate(blocks):
        where = f"{path}: grid[{i}]" if isinstance(grid_raw, list) else f"{path}: grid"
        if not isinstance(block, dict):
            raise ConfigError(f"{where} must be a mapping of config fields to values")
        cell = {}
        for key, values in block.items():
            values = values if isinstance(values, list) else [values]
            if not values:
                raise ConfigError(f"{where}: {key!r} has no values")
            cell[_field_name(key, where, known)] = values
        grid.append(cell)
    seeds = _seeds(data.get("seeds", [0]), str(path))
    resources = _resources(data.get("resources", {}), str(path))
    sweep_dir = Path(data.get("dir") or Path("runs/sweeps") / path.stem)
    return SweepSpec(path, sweep_dir, base, grid, seeds, resources)

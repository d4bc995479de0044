"""Find the runs under run and sweep directories and group them into seeds of one setting.

Only reads: config.yaml as YAML (so runs of older versions and live runs work), metrics.jsonl
and a sweep's sweep.json. Runs with the same config except seed, logdir and the fields a resume
may change (steps, device, ...) are one group; a group's label is its method plus the fields its
sweep file set for it, or else the fields that differ between the groups of its environment.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from peg import config as config_lib
from peg.errors import RunDirError
from peg.report.curves import eval_curve
from peg.sweep import read_sweep

IGNORED = config_lib.RESUMABLE_CHANGES | {"seed", "preset"}
"""Fields that do not make two runs different settings."""
_SLUG_UNSAFE = re.compile(r"[^A-Za-z0-9._=,+-]+")


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mapping to {dotted name: value} (lists as tuples, so values can be compared)."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = tuple(value) if isinstance(value, list) else value
    return out


def method_label(config: dict[str, Any]) -> str:
    """A flat config's method, with an overridden picker or schedule in parentheses."""
    method = str(config["method"])
    extra = [str(config[k]) for k in ("picker", "schedule") if config.get(k)]
    return f"{method} ({', '.join(extra)})" if extra else method


@dataclass
class Run:
    """One run directory and what the report reads from it."""

    path: Path
    slug: str
    """Unique short name (used for its figure files and HTML anchor)."""
    config: dict[str, Any]
    """Flat config: the saved values over the current defaults."""
    config_text: str
    curve: dict[str, list[float]]
    sweep: Path | None = None
    """The sweep directory the run belongs to, if any."""
    cell: dict[str, Any] | None = None
    """Its grid cell in that sweep (the swept fields), if listed in sweep.json."""

    @property
    def env(self) -> str:
        return str(self.config["env"])

    @property
    def method(self) -> str:
        """The method, with an overridden picker or schedule in parentheses."""
        return method_label(self.config)

    @property
    def final(self) -> tuple[int, float] | None:
        """(env step, mean success) of the last evaluation, None before the first."""
        if not self.curve["steps"]:
            return None
        return self.curve["steps"][-1], self.curve["success_mean"][-1]


@dataclass
class Group:
    """The seeds of one setting."""

    env: str
    method: str
    label: str
    runs: list[Run] = field(default_factory=list)


def _read_run(path: Path, slug: str, defaults: dict[str, Any], sweep: Path | None) -> Run:
    text = (path / "config.yaml").read_text()
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise RunDirError(f"{path / 'config.yaml'} is not valid YAML ({e})") from e
    if not isinstance(data, dict) or "env" not in data:
        raise RunDirError(f"{path / 'config.yaml'} is not a peg config")
    return Run(path, slug, {**defaults, **flatten(data)}, text, eval_curve(path), sweep)


def find_runs(paths: list[Path]) -> list[Run]:
    """Every run directory (one holding config.yaml) at or under `paths`, in path order."""
    defaults = flatten(config_lib.to_dict(config_lib.Config()))
    runs: list[Run] = []
    slugs: set[str] = set()
    cells: dict[Path, dict[Path, dict[str, Any]]] = {}
    for root in paths:
        root = Path(root)
        if not root.is_dir():
            raise RunDirError(f"{str(root)!r} is not a directory")
        found = sorted({p.parent for p in root.rglob("config.yaml")})
        if not found:
            raise RunDirError(f"{str(root)!r} holds no run directory (no config.yaml under it)")
        for path in found:
            sweep = next(
                (p for p in [path, *path.parents] if read_sweep(p) is not None),
                None,
            )
            rel = path.relative_to(root) if path != root else Path(root.resolve().name)
            slug = _SLUG_UNSAFE.sub("_", "_".join(p for p in rel.parts if p != "trials"))
            base, i = slug, 1
            while slug in slugs:
                i += 1
                slug = f"{base}_{i}"
            slugs.add(slug)
            run = _read_run(path, slug, defaults, sweep)
            if sweep is not None:
                if sweep not in cells:
                    cells[sweep] = {
                        (sweep / row["logdir"]).resolve(): row.get("cell") or {}
                        for row in read_sweep(sweep) or []
                        if "logdir" in row
                    }
                run.cell = cells[sweep].get(path.resolve())
            runs.append(run)
    return runs


def _show(value: Any) -> str:
    if isinstance(value, tuple):
        return ",".join(_show(v) for v in value)
    return str(value)


def _by_cell(members: list[Run]) -> bool:
    """Whether a setting's runs are trials of one sweep cell."""
    return members[0].cell is not None and all(r.cell == members[0].cell for r in members)


def group_runs(runs: list[Run]) -> list[Group]:
    """Runs grouped by setting; labels name the fields that differ within an environment."""
    keyed: dict[tuple, list[Run]] = {}
    for run in runs:
        key = tuple(sorted((k, v) for k, v in run.config.items() if k not in IGNORED))
        keyed.setdefault(key, []).append(run)
    groups: list[Group] = []
    # Presets change many fields at once: within an environment the preset is named when it
    # differs, and the fields are compared among the groups of one preset only.
    parts_of: dict[tuple[str, tuple], list[tuple[dict[str, Any], list[Run]]]] = {}
    for key, members in keyed.items():
        part = (members[0].env, tuple(members[0].config.get("preset") or ()))
        parts_of.setdefault(part, []).append((dict(key), members))
    presets_per_env: dict[str, int] = {}
    for env, _ in parts_of:
        presets_per_env[env] = presets_per_env.get(env, 0) + 1
    for (env, preset), settings in parts_of.items():
        # Fields that differ among the settings not labelled by a sweep cell.
        plain = [cfg for cfg, members in settings if not _by_cell(members)]
        names = sorted({k for cfg in plain for k in cfg})
        varying = [
            k
            for k in names
            if k not in ("env", "method", "picker", "schedule")
            and len({cfg.get(k) for cfg in plain}) > 1
        ]
        for cfg, members in settings:
            parts = [f"preset={_show(preset)}"] if presets_per_env[env] > 1 else []
            if _by_cell(members):
                # A sweep's trials: the fields the sweep file set for them.
                cell = members[0].cell or {}
                parts += [f"{k}={_show(v)}" for k, v in cell.items() if k != "method"]
            else:
                parts += [f"{k}={_show(cfg.get(k))}" for k in varying]
            method = members[0].method
            label = method + (f" [{', '.join(parts)}]" if parts else "")
            groups.append(Group(env, method, label, members))
    seen: dict[tuple[str, str], int] = {}
    for group in groups:  # equal labels of different settings: name a run of each
        seen[(group.env, group.label)] = seen.get((group.env, group.label), 0) + 1
    for group in groups:
        if seen[(group.env, group.label)] > 1:
            group.label = f"{group.label} ({group.runs[0].slug})"
    return groups

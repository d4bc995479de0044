"""Goal pickers by name. Adding one is a new module plus one line here."""

from __future__ import annotations

import importlib
from typing import Any

from peg.errors import UnknownNameError
from peg.goals.base import GoalPicker

PICKERS: dict[str, str] = {
    "peg": "peg.goals.planner:PEGPicker",
    "random": "peg.goals.simple:RandomPicker",
    "replay": "peg.goals.simple:ReplayPicker",
    "novelty": "peg.goals.novelty:NoveltyPicker",
    "mega": "peg.goals.density:MegaPicker",
    "skewfit": "peg.goals.density:SkewFitPicker",
    "replay-search": "peg.goals.replay_search:ReplaySearchPicker",
}


# Pickers whose goals are stored replay steps, frames included: the only ones that can give goals
# to an environment that cannot render an arbitrary goal vector (`EnvInfo.renders_goals`).
FRAME_PICKERS = ("replay", "replay-search")


def picker_names() -> list[str]:
    return list(PICKERS)


def make_picker(name: str, cfg: Any, env: Any) -> GoalPicker:
    """Build the picker `name` for a run config and environment."""
    if name not in PICKERS:
        raise UnknownNameError(f"unknown picker {name!r}; valid choices: {', '.join(PICKERS)}")
    module, cls = PICKERS[name].split(":")
    return getattr(importlib.import_module(module), cls)(cfg, env)

"""The environment of a run's config: its constructor arguments (Point Maze's layout file, a
gymnasium env's arguments, bounds and evaluation goals) and the values a ``gym:ID`` run fixes
when it starts (written into its config.yaml, so that a resume and `peg eval` use them)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from peg.config import POINTMAZE_ENVS, Config
from peg.envs.base import GoalEnv
from peg.envs.gym_adapter import PREFIX as GYM_PREFIX
from peg.envs.registry import make_env

GYM_RESOLVED = ("eval_goal_values", "goal_low", "goal_high", "state_low", "state_high")
"""The gym section's fields that a run fixes when it starts (None until then)."""


def gym_make_kwargs(cfg: Config) -> dict[str, Any]:
    """``--gym.kwargs key=value`` as a dict, each value read as YAML."""
    pairs = (item.split("=", 1) for item in cfg.gym.kwargs)
    return {key: yaml.safe_load(value) for key, value in pairs}


def env_kwargs(cfg: Config) -> dict[str, Any]:
    """The constructor arguments of the run's env beyond its registered ones."""
    if cfg.env in POINTMAZE_ENVS and cfg.pointmaze.layout is not None:
        return {"layout": cfg.pointmaze.layout}
    if not cfg.env.startswith(GYM_PREFIX):
        return {}
    g = cfg.gym
    goals = None if g.eval_goal_values is None else np.asarray(g.eval_goal_values, np.float32)
    if goals is not None and g.goal_low is not None:
        goals = goals.reshape(-1, len(g.goal_low))
    return {
        "make_kwargs": gym_make_kwargs(cfg),
        "goal_low": g.goal_low,
        "goal_high": g.goal_high,
        "state_low": g.state_low,
        "state_high": g.state_high,
        "eval_goals": goals,
        "num_eval_goals": g.eval_goals,
        "seed": cfg.seed,
    }


def make_run_env(cfg: Config, **kwargs: Any) -> GoalEnv:
    """`make_env` of the run's env with the config's arguments (``kwargs`` on top)."""
    return make_env(cfg.env, **env_kwargs(cfg), **kwargs)


def resolve_env(cfg: Config, logdir: Path) -> None:
    """Fix a ``gym:ID`` run's bounds and evaluation goals in ``cfg`` (in place): those of the
    config saved in ``logdir`` where it is the same env with the same arguments (a resume), else
    those the adapter finds (its spaces, a seeded probe, seeded resets). Other envs are left as
    they are."""
    if not cfg.env.startswith(GYM_PREFIX):
        return
    from peg.run.rundir import load_saved_config

    saved = load_saved_config(logdir)
    same = (
        saved is not None
        and saved.env == cfg.env
        and saved.seed == cfg.seed
        and saved.gym.kwargs == cfg.gym.kwargs
        and saved.gym.eval_goals == cfg.gym.eval_goals
    )
    for name in GYM_RESOLVED:
        if getattr(cfg.gym, name) is None and same:
            setattr(cfg.gym, name, getattr(saved.gym, name))
    if all(getattr(cfg.gym, name) is not None for name in GYM_RESOLVED):
        return
    env = make_run_env(cfg)
    found = {
        "eval_goal_values": env.eval_goals().reshape(-1),
        "goal_low": env.goal_low,
        "goal_high": env.goal_high,
        "state_low": env.observation_space["state"].low,
        "state_high": env.observation_space["state"].high,
    }
    env.close()
    for name, value in found.items():
        if getattr(cfg.gym, name) is None:
            setattr(cfg.gym, name, tuple(float(v) for v in value))

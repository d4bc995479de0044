"""Evaluation: the deterministic achiever on the environment's evaluation goals."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from peg.agent import Agent, obs_spec
from peg.config import Config
from peg.envs.base import GoalEnv
from peg.run.driver import rollout
from peg.run.env_config import make_run_env
from peg.run.schedules import EpisodePlan

ACHIEVER_ONLY = EpisodePlan(achiever_first=True, hand_over=False)


def goal_episodes(
    envs: Sequence[GoalEnv], agent: Agent, goals: np.ndarray, rng: np.random.Generator
) -> list[dict[str, np.ndarray]]:
    """One deterministic achiever episode per goal (rows of `goals`), `len(envs)` at a time;
    episodes end on success."""
    episodes: list[dict[str, np.ndarray]] = []
    for start in range(0, len(goals), len(envs)):
        chunk = goals[start : start + len(envs)]
        episodes += rollout(
            envs[: len(chunk)],
            agent,
            [ACHIEVER_ONLY] * len(chunk),
            lambda i, _lat, _state, chunk=chunk: chunk[i],
            seeds=rng.integers(2**31, size=len(chunk)),
            sample=False,
            stop_on_success=True,
        )
    return episodes


def evaluate(
    envs: Sequence[GoalEnv], agent: Agent, episodes: int, rng: np.random.Generator
) -> dict[str, object]:
    """Success per goal (mean over `episodes`, each the max over its steps), their mean and the
    mean over each of the environment's goal groups. Each episode's goal is
    `GoalEnv.eval_goal` of its goal index, drawn from `rng` (before the episodes' seeds);
    ``"goals"`` is the list `eval_goals()`."""
    goals = envs[0].eval_goals()
    jobs = np.repeat(np.arange(len(goals)), episodes)
    episode_goals = np.stack([envs[0].eval_goal(int(g), rng) for g in jobs])
    success = np.zeros(len(goals))
    for g, ep in zip(jobs, goal_episodes(envs, agent, episode_goals, rng), strict=True):
        success[g] += float(ep["success"].any()) / episodes
    return {
        "success_mean": float(success.mean()),
        "success_per_goal": [float(s) for s in success],
        "success_groups": {
            name: float(success[list(idx)].mean()) for name, idx in envs[0].goal_groups().items()
        },
        "goals": goals.tolist(),
    }


def load_run(logdir: Path, precision: str | None = None) -> tuple[Config, Agent, dict[str, Any]]:
    """(config, agent with the latest checkpoint's weights, checkpoint) of a run directory;
    `precision` (auto, fp32, bf16) overrides the run's for acting.

    Reads the directory only (a damaged checkpoint is renamed to ``*.corrupt`` by the
    checkpointer, as on resume)."""
    from peg.device import pick_device, resolve_precision
    from peg.errors import RunDirError
    from peg.run.checkpoint import Checkpointer
    from peg.run.rundir import load_saved_config

    cfg = load_saved_config(logdir)
    if cfg is None:
        raise RunDirError(f"{str(logdir)!r} is not a run directory (no config.yaml)")
    device = pick_device(cfg.device)
    spec = obs_spec(make_run_env(cfg))
    agent = Agent(spec, cfg, device, resolve_precision(precision or cfg.precision, device))
    state = Checkpointer(Path(logdir) / "checkpoints").load_latest(map_location=device)
    if state is None:
        raise RunDirError(f"{str(logdir)!r} has no loadable checkpoint yet")
    agent.load_full_state(state["agent"])
    return cfg, agent, state


def evaluate_run(
    logdir: Path, episodes: int | None = None, seed: int = 0, precision: str | None = None
) -> dict[str, object]:
    """Evaluate the latest checkpoint of a run directory without changing the directory.

    `seed` fixes the episodes' starts and the latent's samples (the posterior is sampled while
    acting), so the same call gives the same result; `precision` overrides the run's."""
    cfg, agent, state = load_run(logdir, precision)
    torch.manual_seed(seed)
    envs = [make_run_env(cfg) for _ in range(len(make_run_env(cfg).eval_goals()))]
    result = evaluate(envs, agent, episodes or cfg.eval_episodes, np.random.default_rng(seed))
    return {
        **result,
        "env_steps": int(state["counters"]["env_steps"]),
        "precision": agent.precision,
    }

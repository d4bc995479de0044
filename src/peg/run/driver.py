"""Runs batches of episodes in several environments at once with batched policy inference."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from peg.agent import Agent, PolicyState
from peg.envs.base import GoalEnv
from peg.goals.base import Goal, as_goal
from peg.models.rssm import State
from peg.run.schedules import EpisodePlan

# (env index, latent of its first observation (batch 1), underlying start state) -> goal
# (a goal-space vector, or a Goal with its stored frame)
GoalChooser = Callable[[int, State, np.ndarray], np.ndarray | Goal]
# Env steps taken so far in the episodes being collected -> whether the agent's weights changed
# (the trainer runs the updates those steps are owed).
StepHook = Callable[[int], bool]


@dataclass
class HandOver:
    """When the achiever gives way to the explorer (Go-Explore)."""

    goal_steps: int
    threshold: float


def _stack(obs: Sequence[dict], key: str) -> np.ndarray:
    return np.stack([o[key] for o in obs])


def rollout(
    envs: Sequence[GoalEnv],
    agent: Agent | None,
    plans: Sequence[EpisodePlan],
    choose_goal: GoalChooser,
    seeds: Sequence[int],
    hand_over: HandOver | None = None,
    sample: bool = True,
    stop_on_success: bool = False,
    rng: np.random.Generator | None = None,
    on_step: StepHook | None = None,
) -> list[dict[str, np.ndarray]]:
    """One episode in each env, in lockstep; returns one replay-format episode dict per env.

    With `agent=None` actions are uniformly random (prefill). Per-step keys: the observation key,
    ``state`` (underlying), ``action``, ``is_first``, ``success``, ``achiever``; per-episode:
    ``goal`` (goal-space vector).

    Hand-over (as the original's driver): after each step, D on the encoder embeddings of the
    observation reached and of the goal decides whether the achiever gives way for the next
    step, so the achiever always takes at least one step. `on_step(steps)` runs after each
    lockstep step with the env steps taken so far; when it returns True (the weights changed),
    the goals and the observation are encoded anew by the updated encoder.
    """
    n = len(envs)
    key = envs[0].obs_key
    first = [env.reset(seed=int(s)) for env, s in zip(envs, seeds, strict=True)]
    obs = [o for o, _ in first]
    act_dim = envs[0].action_space.shape[0]
    if agent is not None:
        latent = agent.observe(agent.initial(n), _stack(obs, key), np.ones(n, bool))
    goals, infos = [], []
    for i, env in enumerate(envs):
        lat = latent.map(lambda x, i=i: x[i : i + 1]) if agent is not None else None
        goal = as_goal(choose_goal(i, lat, first[i][1]["state"]))
        vector = env.feasible_goal(goal.vector)
        o, info = env.set_goal(vector, goal.observation)
        obs[i] = o
        goals.append(vector)
        infos.append(info)
    steps: list[dict[str, list]] = [
        {
            "state": [infos[i]["state"]],
            key: [obs[i][key]],
            "action": [np.zeros(act_dim, np.float32)],
            "is_first": [True],
            "success": [bool(infos[i]["success"])],
            "achiever": [plans[i].achiever_first],
        }
        for i in range(n)
    ]
    achiever = np.array([p.achiever_first for p in plans])
    may_hand_over = np.array([p.hand_over for p in plans]) & (hand_over is not None)
    live = np.ones(n, bool)
    goal_obs = _stack(obs, "goal")
    goal_embed = None if agent is None else agent.encode_goal(goal_obs)
    t = taken = 0
    while live.any():
        if agent is not None:
            actions = agent.act(latent, goal_embed, torch.as_tensor(achiever), sample).cpu().numpy()
        else:
            rng = rng or np.random.default_rng()
            actions = rng.uniform(-1, 1, (n, act_dim)).astype(np.float32)
        stepped = np.flatnonzero(live)
        for i in stepped:
            o, _, terminated, truncated, info = envs[i].step(actions[i])
            obs[i] = o
            rec = steps[i]
            rec["state"].append(info["state"])
            if key != "state":
                rec[key].append(o[key])
            rec["action"].append(actions[i])
            rec["is_first"].append(False)
            rec["success"].append(bool(info["success"]))
            rec["achiever"].append(bool(achiever[i]))
            if terminated or truncated or (stop_on_success and info["success"]):
                live[i] = False
        t += 1
        taken += len(stepped)
        now = None if agent is None else _stack(obs, key)
        embed = None
        if agent is not None and hand_over is not None and (achiever & may_hand_over).any():
            embed = agent.encode_goal(now)
            dist = agent.goal_distance(embed, goal_embed).cpu().numpy()
            # More than T_G steps, as the original's `goal_time > goal_time_limit`: the
            # achiever acts T_G + 1 steps at most.
            done = (t > hand_over.goal_steps) | (dist < hand_over.threshold)
            achiever = achiever & ~(may_hand_over & done)
        if on_step is not None and on_step(taken) and agent is not None:
            goal_embed, embed = agent.encode_goal(goal_obs), None
        if agent is not None and live.any():
            latent = agent.observe(
                PolicyState(latent, torch.as_tensor(actions, device=agent.device)),
                now,
                np.zeros(n, bool),
                embed,
            )
    episodes = []
    for i in range(n):
        ep = {k: np.asarray(v) for k, v in steps[i].items()}
        ep["action"] = ep["action"].astype(np.float32)
        ep["goal"] = goals[i]
        episodes.append(ep)
    return episodes

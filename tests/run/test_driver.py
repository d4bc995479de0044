"""Go-Explore hand-over, schedules and the episode record."""

from __future__ import annotations

import numpy as np
import torch

from peg.envs.registry import make_env
from peg.run.driver import HandOver, rollout
from peg.run.schedules import EpisodePlan, make_schedule

GO_EXPLORE = EpisodePlan(achiever_first=True, hand_over=True)


def _run(agent, distance_fn, goal_steps=25, threshold=5.0, n=2):
    envs = [make_env("pointmaze") for _ in range(n)]
    agent.goal_distance = distance_fn
    return rollout(
        envs,
        agent,
        [GO_EXPLORE] * n,
        lambda i, lat, state: np.array([9.0, 9.0], np.float32),
        seeds=list(range(n)),
        hand_over=HandOver(goal_steps, threshold),
    )


def test_switch_at_goal_steps_when_goal_seems_far(agent):
    eps = _run(agent, lambda latent, goal: torch.full((latent.deter.shape[0],), 100.0))
    for ep in eps:
        # action t (row t + 1) was chosen by the achiever for t < T_G, then by the explorer.
        assert ep["achiever"][1 : 1 + 25].all()
        assert not ep["achiever"][1 + 25 :].any()
        assert len(ep["action"]) == 51


def test_switch_when_distance_drops_under_threshold(agent):
    calls = {"t": 0}

    def distance(latent, goal):
        calls["t"] += 1
        return torch.full((latent.deter.shape[0],), 10.0 if calls["t"] <= 7 else 4.0)

    eps = _run(agent, distance)
    for ep in eps:
        assert ep["achiever"][1:8].all()
        assert not ep["achiever"][8:].any()


def test_episode_record_layout(agent):
    ep = _run(agent, lambda latent, goal: torch.full((latent.deter.shape[0],), 100.0), n=1)[0]
    assert ep["state"].shape == (51, 2) and ep["state"].dtype == np.float32
    assert ep["action"].shape == (51, 2) and not ep["action"][0].any()
    assert ep["is_first"][0] and not ep["is_first"][1:].any()
    assert np.allclose(ep["goal"], [9, 9])
    assert (np.abs(np.diff(ep["state"], axis=0)) <= 0.95 + 1e-6).all()


def test_schedules():
    ge, lexa, p2e = (make_schedule(n) for n in ("go-explore", "lexa", "p2e"))
    assert ge.plan(0) == GO_EXPLORE
    assert [lexa.plan(i).achiever_first for i in range(4)] == [True, False, True, False]
    assert not any(lexa.plan(i).hand_over for i in range(4))
    assert not p2e.plan(0).achiever_first and not p2e.plan(0).hand_over


def test_random_prefill_needs_no_agent():
    envs = [make_env("pointmaze") for _ in range(3)]
    eps = rollout(
        envs,
        None,
        [GO_EXPLORE] * 3,
        lambda i, lat, s: np.zeros(2, np.float32),
        seeds=[0, 1, 2],
        rng=np.random.default_rng(0),
    )
    assert all(len(ep["action"]) == 51 for ep in eps)
    assert not np.allclose(eps[0]["state"], eps[1]["state"])

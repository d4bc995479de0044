"""Go-Explore hand-over, schedules and the episode record."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from peg.envs.registry import make_env
from peg.run.driver import HandOver, rollout
from peg.run.schedules import EpisodePlan, make_schedule

GO_EXPLORE = EpisodePlan(achiever_first=True, hand_over=True)
GOAL = np.array([9.0, 9.0], np.float32)


def _run(agent, distance_fn=None, goal_steps=25, threshold=5.0, n=2, on_step=None):
    """Go-Explore episodes toward GOAL; `distance_fn` replaces `agent.goal_distance` if given."""
    envs = [make_env("pointmaze") for _ in range(n)]
    if distance_fn is not None:
        agent.goal_distance = distance_fn
    return rollout(
        envs,
        agent,
        [GO_EXPLORE] * n,
        lambda i, lat, state: GOAL,
        seeds=list(range(n)),
        hand_over=HandOver(goal_steps, threshold),
        on_step=on_step,
    )


def _far(embed, goal):
    return torch.full((embed.shape[0],), 100.0)


def test_switch_at_goal_steps_when_goal_seems_far(agent):
    eps = _run(agent, _far)
    for ep in eps:
        # action t (row t + 1) was chosen by the achiever for t <= T_G (T_G + 1 actions, as
        # the original), then by the explorer.
        assert ep["achiever"][1 : 1 + 26].all()
        assert not ep["achiever"][1 + 26 :].any()
        assert len(ep["action"]) == 51


def test_switch_when_distance_drops_under_threshold(agent):
    calls = {"t": 0}

    def distance(embed, goal):
        calls["t"] += 1
        return torch.full((embed.shape[0],), 10.0 if calls["t"] <= 7 else 4.0)

    eps = _run(agent, distance)
    for ep in eps:
        # The 8th test, after the 8th step, is under the threshold: the 9th action is the
        # explorer's.
        assert ep["achiever"][1:9].all()
        assert not ep["achiever"][9:].any()


def _spy_distance(agent):
    """The real `goal_distance`, recording its inputs and outputs."""
    real, calls = agent.goal_distance, []

    def spy(embed, goal):
        out = real(embed, goal)
        calls.append((embed.clone(), goal.clone(), out.clone()))
        return out

    return spy, calls


@pytest.mark.device
def test_hand_over_tests_d_on_the_observation_reached(agent):
    """End to end with the real D: the test runs after each step on the encoder embedding of
    the observation it reached (and of the goal); the first D under the threshold hands over."""
    torch.manual_seed(1)
    spy, calls = _spy_distance(agent)
    (never,) = _run(agent, spy, goal_steps=50, threshold=-np.inf, n=1)
    assert len(calls) == 50  # after each of the 50 steps, none before the first
    goal_embed = agent.encode_goal(GOAL[None])
    for t, (embed, goal, _) in enumerate(calls, start=1):
        torch.testing.assert_close(embed, agent.encode_goal(never["state"][t][None]))
        torch.testing.assert_close(goal, goal_embed)
    dist = np.array([out.item() for *_, out in calls])
    threshold = float(dist[2:12].min()) + 1e-4  # first under it after step 3..12
    first = int(np.flatnonzero(dist < threshold)[0]) + 1
    assert 1 <= first <= 12

    torch.manual_seed(1)
    spy, calls = _spy_distance(agent)
    (ep,) = _run(agent, spy, goal_steps=50, threshold=threshold, n=1)
    np.testing.assert_array_equal(ep["state"][: first + 1], never["state"][: first + 1])
    assert ep["achiever"][1 : first + 1].all() and not ep["achiever"][first + 1 :].any()
    assert len(calls) == first  # no D test once every env has handed over


def _constant_d(agent, value: float) -> None:
    """Make D output `value` (normalised by the horizon) for every pair."""
    last = agent.achiever.distance.net[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.fill_(value)


def test_goal_distance_is_d_in_env_steps(agent, debug_cfg):
    """The real `Agent.goal_distance` is D's output times the imagination horizon: D learns
    (j - i) / horizon, the hand-over threshold is in env steps."""
    horizon = debug_cfg.behavior.horizon
    embed = agent.encode_goal(np.array([[1.0, 2.0], [8.0, 3.0]], np.float32))
    goal = agent.encode_goal(np.repeat(GOAL[None], 2, 0))
    raw = agent.achiever.distance(embed, goal)
    torch.testing.assert_close(agent.goal_distance(embed, goal), raw * horizon)
    _constant_d(agent, 0.6)
    torch.testing.assert_close(agent.goal_distance(embed, goal), torch.full((2,), 0.6 * horizon))


@pytest.mark.device
def test_hand_over_threshold_is_in_env_steps_end_to_end(agent, debug_cfg):
    """With the real `goal_distance` and D constant at 0.6 (0.6 x horizon = 3 env steps): a
    threshold of 2 steps keeps the achiever for T_G + 1 steps, one of 4 steps hands over after
    the first."""
    assert debug_cfg.behavior.horizon == 5
    _constant_d(agent, 0.6)
    for threshold, achiever_steps in ((2.0, 26), (4.0, 1)):
        for ep in _run(agent, goal_steps=25, threshold=threshold):
            assert ep["achiever"][1 : 1 + achiever_steps].all(), threshold
            assert not ep["achiever"][1 + achiever_steps :].any(), threshold


@pytest.mark.device
def test_the_achiever_always_takes_the_first_step(agent):
    """Even a goal D already calls reached (or T_G = 0) lets the achiever act once."""
    for threshold, goal_steps in ((np.inf, 25), (5.0, 0)):
        for ep in _run(agent, goal_steps=goal_steps, threshold=threshold):
            assert ep["achiever"][1] and not ep["achiever"][2:].any()


@pytest.mark.device
def test_on_step_sees_the_steps_taken_and_new_weights_reach_the_policies(agent):
    """The hook runs after every lockstep step; after it reports new weights, the goals are
    encoded by the new encoder."""
    seen = []

    def on_step(taken: int) -> bool:
        seen.append(taken)
        if taken == 20:
            with torch.no_grad():
                for p in agent.wm.encoder.parameters():
                    p.mul_(1.5)
            return True
        return False

    spy, calls = _spy_distance(agent)
    before = agent.encode_goal(GOAL[None])
    _run(agent, spy, goal_steps=50, threshold=-np.inf, on_step=on_step)
    assert seen == list(range(2, 101, 2))  # 2 envs, 50 steps
    after = agent.encode_goal(GOAL[None])
    assert not torch.equal(before, after)
    for t, (_, goal, _) in enumerate(calls, start=1):
        torch.testing.assert_close(goal, (before if t <= 10 else after).expand(2, -1))


@pytest.mark.device
def test_episode_record_layout(agent):
    ep = _run(agent, _far, n=1)[0]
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

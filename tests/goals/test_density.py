"""MEGA and Skew-Fit: lowest density, inverse-density frequencies, fallback, bounds, resume."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from peg.config import validate
from peg.errors import ConfigError
from peg.goals.density import MegaPicker, SkewFitPicker, inverse_density_probs
from peg.goals.registry import make_picker


def cluster_with_outliers(rng, cluster: int, outliers: np.ndarray) -> np.ndarray:
    """One episode: `cluster` states tightly around (2, 2), then the outliers."""
    return np.vstack([rng.normal(2.0, 0.02, (cluster, 2)), outliers])


def kde_log_density(points, data, bandwidth):
    """Gaussian KDE log density on z-scored data, written out by hand."""
    mean, std = data.mean(0), data.std(0)
    z, zd = (points - mean) / std, (data - mean) / std
    sq = ((z[:, None] - zd[None]) ** 2).sum(-1)
    d = data.shape[1]
    kernel = np.exp(-sq / (2 * bandwidth**2)) / (2 * np.pi * bandwidth**2) ** (d / 2)
    return np.log(kernel.mean(1))


def make(cls, debug_cfg, maze, **density):
    for key, value in density.items():
        setattr(debug_cfg.density, key, value)
    return cls(debug_cfg, maze)


def test_mega_picks_the_far_outlier(debug_cfg, maze, replay_of, context):
    rng = np.random.default_rng(0)
    states = cluster_with_outliers(rng, 50, np.array([[8.0, 8.0]]))
    replay = replay_of(states, rng.normal(2.0, 0.02, (51, 2)))
    picker = make(MegaPicker, debug_cfg, maze, fit_states=1000, candidates=1000)
    np.testing.assert_array_equal(picker.pick(context(replay)), [8.0, 8.0])


def test_log_density_matches_a_hand_written_kde(debug_cfg, maze, replay_of, context):
    rng = np.random.default_rng(1)
    states = rng.uniform(0, 9, (41, 2)).astype(np.float32)
    picker = make(MegaPicker, debug_cfg, maze, fit_states=100, candidates=100, bandwidth=0.3)
    picker.pick(context(replay_of(states)))
    probe = rng.uniform(0, 9, (7, 2))
    np.testing.assert_allclose(
        picker.log_density(probe), kde_log_density(probe, states.astype(np.float64), 0.3)
    )


def test_inverse_density_probabilities_do_not_overflow():
    p = inverse_density_probs(np.array([-1000.0, -1001.0, 0.0]))
    e = np.exp(-1.0)
    np.testing.assert_allclose(p, [e / (1 + e), 1 / (1 + e), 0.0], atol=1e-300)


def test_skewfit_frequencies_favour_rare_states(debug_cfg, maze, replay_of, context):
    rng = np.random.default_rng(2)
    rare = np.stack([np.linspace(3, 9, 11), np.linspace(9, 3, 11)], 1)
    states = cluster_with_outliers(rng, 40, rare)
    picker = make(SkewFitPicker, debug_cfg, maze, fit_states=100, candidates=100)
    ctx = context(replay_of(states), seed=2)
    picks = np.array([picker.pick(ctx) for _ in range(400)])
    is_rare = np.linalg.norm(picks - 2.0, axis=1) > 0.5
    # Expected: every row once as a candidate, p proportional to 1 / density.
    p = inverse_density_probs(kde_log_density(states, states, 0.1))
    expected = p[40:].sum()
    assert expected > 0.9 > 11 / 51  # rare states are 22 % of the replay
    assert abs(is_rare.mean() - expected) < 4 * np.sqrt(expected * (1 - expected) / 400) + 1e-3
    assert is_rare.mean() > 0.8


@pytest.mark.parametrize("cls", [MegaPicker, SkewFitPicker])
def test_empty_replay_falls_back_to_the_start_state(debug_cfg, maze, context, cls):
    ctx = context()
    np.testing.assert_array_equal(cls(debug_cfg, maze).pick(ctx), ctx.state)


@pytest.mark.parametrize("name", ["mega", "skewfit"])
def test_goals_are_replay_states_in_bounds(
    debug_cfg, maze, random_replay, context, name, in_bounds
):
    picker = make_picker(name, debug_cfg, maze)
    assert picker.name == name
    states = np.concatenate([ep["state"] for ep in random_replay.episodes()])
    ctx = context(random_replay)
    for _ in range(5):
        goal = picker.pick(ctx)
        in_bounds(goal, maze)
        assert (states == goal).all(1).any()


@pytest.mark.parametrize("cls", [MegaPicker, SkewFitPicker])
def test_same_seed_same_goals_and_resume(debug_cfg, maze, random_replay, context, cls):
    # 306 rows > 200 candidates: candidates and fit states are random draws.
    kwargs = dict(fit_states=200, candidates=200, refit_every=3)
    a, b = make(cls, debug_cfg, maze, **kwargs), make(cls, debug_cfg, maze, **kwargs)
    ctx_a, ctx_b = context(random_replay, seed=9), context(random_replay, seed=9)
    first = [a.pick(ctx_a) for _ in range(4)]
    np.testing.assert_array_equal(first, [b.pick(ctx_b) for _ in range(4)])

    saved = io.BytesIO()
    torch.save(a.state_dict(), saved)
    saved.seek(0)
    resumed = make(cls, debug_cfg, maze, **kwargs)
    resumed.load_state_dict(torch.load(saved, weights_only=False))
    ctx_r = context(random_replay)
    ctx_r.rng.bit_generator.state = ctx_a.rng.bit_generator.state
    np.testing.assert_array_equal(
        [a.pick(ctx_a) for _ in range(5)], [resumed.pick(ctx_r) for _ in range(5)]
    )


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("fit_states", 0, "density.fit_states must be a positive integer, got 0"),
        ("refit_every", -1, "density.refit_every must be a positive integer, got -1"),
        ("bandwidth", 0.0, "density.bandwidth must be > 0, got 0.0"),
    ],
)
def test_config_rejects_bad_values(debug_cfg, field, value, message):
    setattr(debug_cfg.density, field, value)
    with pytest.raises(ConfigError, match=message):
        validate(debug_cfg)

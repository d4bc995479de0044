"""Known answers for the algorithm's pieces."""

from __future__ import annotations

import math

import numpy as np
import torch

from peg.behavior.achiever import TemporalDistance
from peg.behavior.actor_critic import lambda_returns
from peg.config import BehaviorConfig
from peg.models.nets import EnsembleMLP, TruncatedNormal


def test_temporal_distance_labels_on_a_hand_made_rollout():
    cfg = BehaviorConfig(units=8, layers=1, horizon=15, td_positives=4000, td_negative_factor=0.5)
    td = TemporalDistance(embed_dim=1, cfg=cfg)
    cur_t, cur_b, goal_t, goal_b, labels = td.pairs(length=16, rollouts=3)
    n_pos = cfg.td_positives
    # Positives: same rollout, goal not before the current state, label (j - i) / 15.
    assert torch.equal(cur_b[:n_pos], goal_b[:n_pos])
    assert (goal_t[:n_pos] >= cur_t[:n_pos]).all()
    assert torch.allclose(labels[:n_pos], (goal_t[:n_pos] - cur_t[:n_pos]).float() / 15)
    assert labels[:n_pos].max() <= 1.0
    # Negatives: different rollouts, label 16 / 15.
    assert len(labels) == n_pos + 2000
    assert (cur_b[n_pos:] != goal_b[n_pos:]).all()
    assert torch.allclose(labels[n_pos:], torch.full((2000,), 16 / 15))
    # A rollout whose embedding is its time index: D can fit the labels exactly in principle.
    embeds = torch.arange(16.0).view(16, 1, 1).expand(16, 3, 1)
    x = embeds[cur_t, cur_b]
    g = embeds[goal_t, goal_b]
    assert torch.allclose((g - x).squeeze(-1)[:n_pos] / 15, labels[:n_pos])


def test_no_negatives_for_point_maze_factor_zero():
    td = TemporalDistance(4, BehaviorConfig(units=8, layers=1, td_negative_factor=0.0))
    assert len(td.pairs(16, 5)[-1]) == 256


def test_lambda_returns_known_answer():
    rewards = torch.tensor([[1.0], [2.0]])
    values = torch.tensor([[0.0], [10.0], [20.0]])
    g, lam = 0.5, 0.5
    r1 = 2.0 + g * 20.0
    r0 = 1.0 + g * ((1 - lam) * 10.0 + lam * r1)
    out = lambda_returns(rewards, values, g, lam)
    assert torch.allclose(out, torch.tensor([[r0], [r1]]))
    # lambda = 1 is the discounted Monte-Carlo return bootstrapped at the end.
    assert torch.allclose(
        lambda_returns(rewards, values, g, 1.0)[0], torch.tensor([1 + g * 2 + g * g * 20])
    )


def test_truncated_normal_stays_in_bounds_and_entropy_matches_numeric():
    loc, scale = torch.tensor([0.9, -0.3]), torch.tensor([0.5, 2.0])
    d = TruncatedNormal(loc, scale)
    x = torch.stack([d.rsample() for _ in range(2000)])
    assert (x > -1).all() and (x < 1).all()
    grid = torch.linspace(-1, 1, 20001)
    z = d._z
    pdf = torch.exp(-0.5 * ((grid[:, None] - loc) / scale) ** 2) / (
        scale * math.sqrt(2 * math.pi) * z
    )
    numeric = -(pdf * torch.log(pdf)).sum(0) * (2 / 20000)
    assert torch.allclose(d.entropy(), numeric, atol=1e-3)


def test_ensemble_heads_are_independent_mlps():
    ens = EnsembleMLP(heads=3, inp=4, out=2, units=5, layers=2)
    x = torch.randn(7, 4)
    out = ens(x)
    assert out.shape == (3, 7, 2)
    for k in range(3):
        h = x
        for i, (w, b) in enumerate(zip(ens.weights, ens.biases, strict=True)):
            h = h @ w[k] + b[k]
            if i < len(ens.weights) - 1:
                h = torch.nn.functional.elu(h)
        assert torch.allclose(out[k], h, atol=1e-5)
    assert not np.allclose(out[0].detach(), out[1].detach())

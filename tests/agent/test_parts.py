"""Known answers for the algorithm's pieces."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch

from peg.agent import _as_floats
from peg.behavior.achiever import TemporalDistance
from peg.behavior.actor_critic import frozen, lambda_returns
from peg.behavior.explorer import Disagreement
from peg.config import BehaviorConfig
from peg.models.nets import EnsembleMLP, TruncatedNormal


def test_temporal_distance_labels_on_a_hand_made_rollout():
    cfg = BehaviorConfig(units=8, layers=1, horizon=15, td_positives=4000, td_negative_factor=0.5)
    td = TemporalDistance(embed_dim=1, cfg=cfg)
    # Six rollouts started from three replay sequences (two each).
    sequence = torch.tensor([0, 0, 1, 1, 2, 2])
    pos, neg = td.pairs(length=16, sequence=sequence)
    # Positives: same rollout, goal not before the current state, label (j - i) / 15, over the
    # first 15 of the 16 states (the original's grid over imag_horizon = 15 time indices).
    assert torch.equal(pos.cur_b, pos.goal_b)
    assert (pos.goal_t >= pos.cur_t).all()
    assert set(pos.cur_t.tolist()) == set(pos.goal_t.tolist()) == set(range(15))
    assert torch.allclose(pos.labels, (pos.goal_t - pos.cur_t).float() / 15)
    assert pos.labels.max() <= 14 / 15
    # Uniform over the 120 pairs i <= j: 15 of them have gap 0 (the old min/max draw gave 1/15).
    assert abs(float((pos.labels == 0).float().mean()) - 15 / 120) < 0.03
    # Negatives: any states of rollouts of different replay sequences, label 16 / 15.
    assert len(neg.labels) == 2000
    assert (sequence[neg.cur_b] != sequence[neg.goal_b]).all()
    assert set(neg.goal_b.tolist()) == set(range(6))
    assert set(neg.cur_t.tolist()) == set(neg.goal_t.tolist()) == set(range(16))
    assert torch.allclose(neg.labels, torch.full((2000,), 16 / 15))
    # A rollout whose embedding is its time index: D can fit the labels exactly in principle.
    embeds = torch.arange(16.0).view(16, 1, 1).expand(16, 6, 1)
    x, g = embeds[pos.cur_t, pos.cur_b], embeds[pos.goal_t, pos.goal_b]
    assert torch.allclose((g - x).squeeze(-1) / 15, pos.labels)


def test_no_negatives_for_factor_zero_or_a_single_sequence():
    td = TemporalDistance(4, BehaviorConfig(units=8, layers=1, td_negative_factor=0.0))
    pos, neg = td.pairs(16, torch.arange(5))
    assert len(pos.labels) == 256 and neg is None
    td = TemporalDistance(4, BehaviorConfig(units=8, layers=1, td_negative_factor=0.1))
    assert td.pairs(16, torch.zeros(5, dtype=torch.long))[1] is None
    assert len(td.pairs(16, torch.arange(5))[1].labels) == 25


def test_temporal_distance_loss_weighs_negatives_as_much_as_positives():
    cfg = BehaviorConfig(units=8, layers=1, horizon=15, td_positives=256, td_negative_factor=0.1)
    td = TemporalDistance(embed_dim=2, cfg=cfg)
    before = copy.deepcopy(td)
    embeds, sequence = torch.randn(16, 4, 2), torch.arange(4)
    torch.manual_seed(3)
    loss = float(td.update(embeds, sequence)["td/loss"])
    torch.manual_seed(3)  # the same pairs, scored by D as it was before its step
    pos, neg = before.pairs(16, sequence)
    with torch.no_grad():
        err = [
            (before(embeds[p.cur_t, p.cur_b], embeds[p.goal_t, p.goal_b]) - p.labels).pow(2)
            for p in (pos, neg)
        ]
    # Each term is its own mean (the original), not one mean over 281 pairs.
    assert math.isclose(loss, float(err[0].mean() + err[1].mean()), rel_tol=1e-5)
    assert not math.isclose(loss, float(torch.cat(err).mean()), rel_tol=1e-3)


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


@pytest.mark.parametrize("inp", [4, 6], ids=["per-head-products", "one-shared-product"])
def test_ensemble_heads_are_independent_mlps(inp):
    ens = EnsembleMLP(heads=3, inp=inp, out=2, units=5, layers=2)
    x = torch.randn(7, inp)
    out = ens(x)  # one input shared by every head
    per_head = torch.randn(3, 7, inp)
    assert out.shape == (3, 7, 2)
    assert torch.allclose(ens(x.expand(3, 7, inp)), out, atol=1e-6)
    for k in range(3):
        assert torch.allclose(ens(per_head)[k], ens(per_head[k])[k], atol=1e-6)
        h = x
        for i, (w, b) in enumerate(zip(ens.weights, ens.biases, strict=True)):
            h = h @ w[k] + b[k]
            if i < len(ens.weights) - 1:
                h = torch.nn.functional.elu(h)
        assert torch.allclose(out[k], h, atol=1e-5)
    assert not np.allclose(out[0].detach(), out[1].detach())


@pytest.mark.parametrize(
    ("units", "layers"),
    [(8, 2), (4, 2), (8, 1)],
    ids=["per-head-first-layer", "shared-first-layer", "one-layer"],
)
def test_disagreement_reward_in_chunks_matches_the_plain_formula(monkeypatch, units, layers):
    torch.manual_seed(0)
    # The input is 8 wide: units 4 take the shared first-layer product, 8 the per-head one.
    cfg = BehaviorConfig(ensemble=4, units=units, layers=layers)
    disagreement = Disagreement(feat_size=6, action_dim=2, stoch=5, cfg=cfg).double()
    feat = torch.randn(3, 7, 6, dtype=torch.float64, requires_grad=True)
    action = torch.randn(3, 7, 2, dtype=torch.float64, requires_grad=True)

    def plain() -> torch.Tensor:
        preds = disagreement.heads(torch.cat([feat, action], -1).reshape(21, 8))
        # The population std over the heads, as the original's tf.math.reduce_std.
        return (preds.var(0, correction=0) + 1e-8).sqrt().mean(-1).reshape(3, 7)

    weights = torch.arange(7.0, dtype=torch.float64)
    expected = plain()
    expected_grads = torch.autograd.grad((expected * weights).sum(), [feat, action])
    # 3 rows per chunk: the 21 rows make 7 chunks.
    monkeypatch.setattr(Disagreement, "CHUNK_ELEMENTS", 4 * (units * layers + 5) * 3)
    with frozen(disagreement):
        reward = disagreement.reward(feat, action)
        grads = torch.autograd.grad((reward * weights).sum(), [feat, action])
        assert torch.autograd.gradcheck(disagreement.reward, (feat, action))
    torch.testing.assert_close(reward, expected)
    for got, want in zip(grads, expected_grads, strict=True):
        torch.testing.assert_close(got, want)
    with torch.no_grad():
        torch.testing.assert_close(disagreement.reward(feat, action), expected)
    # Under bf16 autocast (where the CPU or GPU has bf16) the heads run in float32: the same
    # reward and gradient to float32 precision.
    disagreement.float()
    feat32, action32 = (t.detach().float().requires_grad_() for t in (feat, action))
    with frozen(disagreement), torch.autocast("cpu", dtype=torch.bfloat16):
        reward = disagreement.reward(feat32, action32)
    grad = torch.autograd.grad((reward * weights.float()).sum(), feat32)[0]
    assert reward.dtype == torch.float32 and grad.dtype == torch.float32
    torch.testing.assert_close(reward, expected.float())
    torch.testing.assert_close(grad, expected_grads[0].float())


def test_update_metrics_reach_the_host_as_the_same_floats():
    metrics = {
        "loss": torch.tensor(0.1),
        "skipped": 1.0,
        "entropy": torch.tensor(3.3, dtype=torch.bfloat16),
        "kl": torch.tensor(1e-9, dtype=torch.float64),
    }
    floats = _as_floats(metrics)
    assert list(floats) == list(metrics)
    assert floats == {k: float(v) for k, v in metrics.items()}
    assert all(type(v) is float for v in floats.values())

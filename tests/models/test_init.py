"""Keras's default initialisation, the original's, and float32 outputs under bf16 autocast."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from peg.agent import Agent, obs_spec
from peg.config import base_config
from peg.envs.registry import make_env
from peg.models.nets import EnsembleMLP

KINDS = (nn.Linear, nn.Conv2d, nn.ConvTranspose2d)


def _fans(layer: nn.Module) -> tuple[int, int]:
    """(fan_in, fan_out) as Keras counts them: inputs and outputs times the kernel's area."""
    area = math.prod(layer.kernel_size) if isinstance(layer, nn.Conv2d | nn.ConvTranspose2d) else 1
    if isinstance(layer, nn.Linear):
        return layer.in_features, layer.out_features
    return layer.in_channels * area, layer.out_channels * area


def _assert_glorot(weight: torch.Tensor, fan_in: int, fan_out: int, name: str) -> None:
    """Uniform in +-sqrt(6 / (fan_in + fan_out)): variance 2 / (fan_in + fan_out), checked to
    5 standard errors of the sample variance of n uniform draws (relative sqrt(0.8 / n))."""
    want = 2.0 / (fan_in + fan_out)
    weight, n = weight.detach(), weight.numel()
    assert float(weight.abs().max()) <= math.sqrt(3 * want) * (1 + 1e-6), name
    got = float(weight.double().pow(2).mean())
    assert abs(got / want - 1) < 5 * math.sqrt(0.8 / n), (name, got, want)


@pytest.mark.parametrize("env", ["pointmaze", "pointmaze-pixel"])
def test_every_layer_is_glorot_uniform_with_zero_biases(env):
    torch.manual_seed(0)
    agent = Agent(
        obs_spec(make_env(env)), base_config(env, ("paper",)), torch.device("cpu"), "fp32"
    )
    kinds = set()
    for name, layer in agent.named_modules():
        if isinstance(layer, KINDS):
            kinds.add(next(kind for kind in KINDS if isinstance(layer, kind)))
            _assert_glorot(layer.weight, *_fans(layer), name)
            assert layer.bias is None or not layer.bias.any(), name
        elif isinstance(layer, nn.LayerNorm):
            assert (layer.weight == 1).all() and not layer.bias.any(), name
        elif isinstance(layer, EnsembleMLP):
            for i, (w, b) in enumerate(zip(layer.weights, layer.biases, strict=True)):
                for k in range(layer.heads):
                    _assert_glorot(w[k], w.shape[1], w.shape[2], f"{name} layer {i} head {k}")
                assert not b.any(), name
    assert kinds == (set(KINDS) if env.endswith("pixel") else {nn.Linear})


def test_ensemble_heads_start_far_apart():
    """Keras's init spreads the heads about 7x more than PyTorch's default did (issue 22)."""
    torch.manual_seed(0)
    x = torch.randn(1000, 252)
    with torch.no_grad():
        spread = EnsembleMLP(10, 252, 50, 400, 4)(x).std(0, correction=0).mean()
    # PyTorch's default (kaiming-uniform a=sqrt(5), uniform biases) gave about 0.06 here.
    assert float(spread) > 0.3

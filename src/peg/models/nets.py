"""Small network pieces: MLPs, a LayerNorm GRU cell, a batched ensemble, a truncated normal and
the conv image encoder and decoder.

ELUs run in place here and in the RSSM: each follows a linear or conv layer, whose backward pass
does not need its output, so autograd keeps the activation once (ELU's result) instead of twice.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import math
from collections.abc import Callable, Iterator, Sequence

import torch
from torch import nn


@contextlib.contextmanager
def requires_grad_flags(params: Sequence[nn.Parameter], flags: Sequence[bool]) -> Iterator[None]:
    """Set each parameter's `requires_grad` to its flag; the previous flags return on exit."""
    before = [p.requires_grad for p in params]
    for p, flag in zip(params, flags, strict=True):
        p.requires_grad_(flag)
    try:
        yield
    finally:
        for p, flag in zip(params, before, strict=True):
            p.requires_grad_(flag)


def glorot_(module: nn.Module) -> nn.Module:
    """Keras's default initialisation, the original's: glorot-uniform weights (variance
    2 / (fan_in + fan_out)) and zero biases for every linear, conv and transposed conv in
    `module`; LayerNorms keep ones and zeros. Returns the module."""
    for layer in module.modules():
        if isinstance(layer, nn.Linear | nn.Conv2d | nn.ConvTranspose2d):
            nn.init.xavier_uniform_(layer.weight)
            if layer.bias is not None:
                nn.init.zeros_(layer.bias)
    return module


def autocast_off(device: torch.device) -> contextlib.AbstractContextManager[None]:
    """No autocast inside: layers run in their weights' dtype (float32)."""
    return torch.autocast(device.type, enabled=False)


class _Float32:
    """Runs the layer in float32 under autocast (its input cast to the weights' dtype).

    For the output layers whose outputs a loss or a distribution reads: the original's float16
    heads round them to 11 significant bits, bf16 to 8 (docs/results/speed.md has the cost)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        with autocast_off(x.device):
            return super().forward(x.to(self.weight.dtype))


class Float32Linear(_Float32, nn.Linear):
    """`nn.Linear` in float32 under autocast (same parameters and checkpoint keys)."""


class Float32ConvTranspose2d(_Float32, nn.ConvTranspose2d):
    """`nn.ConvTranspose2d` in float32 under autocast (same parameters and checkpoint keys)."""


def mlp(inp: int, out: int, units: int, layers: int, out_act: bool = False) -> nn.Sequential:
    """`layers` hidden ELU layers of `units`, then a linear output (ELU too when `out_act`),
    Keras-initialised. Without `out_act` the network is a head: its output layer runs in
    float32 under autocast."""
    mods: list[nn.Module] = []
    size = inp
    for _ in range(layers):
        mods += [nn.Linear(size, units), nn.ELU(inplace=True)]
        size = units
    if out_act:
        mods += [nn.Linear(size, out), nn.ELU(inplace=True)]
    else:
        mods.append(Float32Linear(size, out))
    return glorot_(nn.Sequential(*mods))


class LayerNormGRUCell(nn.Module):
    """GRU cell with LayerNorm on the gate pre-activations (DreamerV2's cell, update bias -1):
    as the original's, the dense layer has a bias and the LayerNorm Keras's epsilon, 1e-3."""

    def __init__(self, inp: int, size: int) -> None:
        super().__init__()
        self.linear = glorot_(nn.Linear(inp + size, 3 * size))
        self.norm = nn.LayerNorm(3 * size, eps=1e-3)

    def forward(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        parts = self.norm(self.linear(torch.cat([x, h], -1)))
        reset, cand, update = parts.chunk(3, -1)
        reset = torch.sigmoid(reset)
        cand = torch.tanh(reset * cand)
        update = torch.sigmoid(update - 1.0)
        return update * cand + (1.0 - update) * h


RowScore = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]
"""(K, rows, out) outputs -> (rows,) scores and their gradient for the outputs (K, rows, out)."""


class EnsembleMLP(nn.Module):
    """K independent MLPs evaluated with one batched matrix product per layer, Keras-initialised
    per head. They run in float32 under autocast: the spread of near-identical heads is far
    below bf16's rounding of their activations (docs/results/speed.md)."""

    def __init__(self, heads: int, inp: int, out: int, units: int, layers: int) -> None:
        super().__init__()
        if layers < 1:
            raise ValueError(f"EnsembleMLP needs at least one hidden layer, got layers={layers}")
        sizes = [inp] + [units] * layers + [out]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for a, b in itertools.pairwise(sizes):
            w = torch.empty(heads, a, b)
            for k in range(heads):  # glorot_ per head: fan_in a, fan_out b
                nn.init.xavier_uniform_(w[k])
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(torch.zeros(heads, 1, b)))
        self.heads = heads

    def _hidden(self, x: torch.Tensor, shared_first: torch.Tensor | None) -> list[torch.Tensor]:
        """Each hidden layer's output after its ELU, (K, N, units), for x (N, inp) shared by all
        heads, or (K, N, inp); the first layer as one product by `shared_first` (from
        `_shared_first_weight`) when given, else as per-head products."""
        w, b = self.weights[0], self.biases[0]
        k, _, units = w.shape
        if shared_first is not None:
            flat = torch.addmm(b.reshape(1, k * units), x, shared_first)
            h = flat.reshape(-1, k, units).transpose(0, 1)
        else:
            h = torch.baddbmm(b, x.expand(k, *x.shape[-2:]), w)
        outs = [nn.functional.elu(h, inplace=True)]
        for w, b in zip(self.weights[1:-1], self.biases[1:-1], strict=True):
            outs.append(nn.functional.elu(torch.baddbmm(b, outs[-1], w), inplace=True))
        return outs

    def _shares_first_product(self, x: torch.Tensor) -> bool:
        """Whether x goes through all heads' first layers as one (N, inp) x (inp, K * units)
        product: for a shared input wider than the hidden layer. Its gradient is one product
        too, where per-head products would make a (K, N, inp) gradient and sum it. With
        inp <= units the per-head products are faster (their output is contiguous):
        docs/results/speed.md."""
        _, inp, units = self.weights[0].shape
        return x.dim() == 2 and inp > units

    def _shared_first_weight(self) -> torch.Tensor:
        """The first layer's weights as one (inp, K * units) matrix."""
        w = self.weights[0]
        return w.permute(1, 0, 2).reshape(w.shape[1], -1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (N, inp) shared by all heads, or (K, N, inp). Returns (K, N, out)."""
        with autocast_off(x.device):
            x = x.to(self.weights[0].dtype)
            shared = self._shared_first_weight() if self._shares_first_product(x) else None
            return torch.baddbmm(self.biases[-1], self._hidden(x, shared)[-1], self.weights[-1])

    def rows_with_input_grad(
        self,
        parts: Sequence[torch.Tensor],
        chunk_elements: int,
        score: RowScore,
        input_grad: bool,
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """A score of each row's K outputs, (N,), and, when `input_grad`, its gradient for the
        shared input x (N, inp), a chunk of rows at a time: as many rows as keep the chunk's
        activations (every layer's outputs, all heads) within `chunk_elements`. x is given as
        its parts (N, inp_i), concatenated one chunk at a time.

        `score` maps one chunk's outputs (K, rows, out) to the scores (rows,) and their
        gradient for the outputs. The backward pass through the layers is written out here, so
        only one chunk's activations ever exist: the (K, N, units) layers of all N rows, which
        autograd would keep, are never made. Call it without autograd (the weights get no
        gradient)."""
        first = parts[0]
        n, inp = first.shape[0], sum(part.shape[-1] for part in parts)
        rows = max(1, chunk_elements // (self.heads * sum(w.shape[-1] for w in self.weights)))
        # The parts are 2-D like x, so the rule needs only one of them.
        shared_first = self._shared_first_weight() if self._shares_first_product(first) else None
        x_dtype = functools.reduce(torch.promote_types, (part.dtype for part in parts))
        scores = torch.empty(
            n, device=first.device, dtype=torch.promote_types(x_dtype, torch.float32)
        )
        grad = first.new_empty(n, inp, dtype=x_dtype) if input_grad else None
        with autocast_off(first.device):
            for i in range(0, n, rows):
                x = torch.cat([part[i : i + rows] for part in parts], -1)
                hidden = self._hidden(x.to(self.weights[0].dtype), shared_first)
                out = torch.baddbmm(self.biases[-1], hidden[-1], self.weights[-1])
                value, d_out = score(out)
                scores[i : i + rows] = value
                if grad is None:
                    continue
                g = torch.bmm(d_out.to(out.dtype), self.weights[-1].transpose(1, 2))
                for layer in range(len(hidden) - 1, -1, -1):
                    # ELU's backward from its output (alpha 1: dy/dx = y + 1 where y < 0).
                    g = torch.ops.aten.elu_backward(g, 1.0, 1.0, 1.0, True, hidden[layer])
                    if layer:
                        g = torch.bmm(g, self.weights[layer].transpose(1, 2))
                if shared_first is not None:
                    k, count, units = g.shape
                    flat = g.transpose(0, 1).reshape(count, k * units)
                    grad[i : i + rows] = flat @ shared_first.T
                else:
                    grad[i : i + rows] = torch.bmm(g, self.weights[0].transpose(1, 2)).sum(0)
        return scores, grad


def sigmoid_std(x: torch.Tensor, min_std: float = 0.1) -> torch.Tensor:
    """Dreamer's positive std parameterisation: 2 * sigmoid(x / 2) + min_std."""
    return 2.0 * torch.sigmoid(x / 2.0) + min_std


_SQRT2 = math.sqrt(2.0)


def _ndtr(x: torch.Tensor) -> torch.Tensor:
    return 0.5 * (1.0 + torch.erf(x / _SQRT2))


class TruncatedNormal:
    """Normal(loc, scale) truncated to [low, high] with reparameterised samples (inverse CDF)."""

    def __init__(
        self, loc: torch.Tensor, scale: torch.Tensor, low: float = -1.0, high: float = 1.0
    ) -> None:
        self.loc, self.scale, self.low, self.high = loc, scale, low, high
        self._alpha = (low - loc) / scale
        self._beta = (high - loc) / scale
        self._cdf_a = _ndtr(self._alpha)
        self._z = (_ndtr(self._beta) - self._cdf_a).clamp_min(1e-6)

    def rsample(self) -> torch.Tensor:
        """A reparameterised sample, clipped to [low + 1e-6, high - 1e-6] with a
        straight-through gradient (the sample's own), as DreamerV2's `TruncNormalDist`."""
        u = torch.rand_like(self.loc)
        p = (self._cdf_a + u * self._z).clamp(1e-6, 1 - 1e-6)  # erfinv finite
        x = self.loc + self.scale * _SQRT2 * torch.erfinv(2 * p - 1)
        clipped = x.detach().clamp(self.low + 1e-6, self.high - 1e-6)
        return x - x.detach() + clipped  # (x - x) + clipped: exactly the clipped value

    def mode(self) -> torch.Tensor:
        return self.loc.clamp(self.low, self.high)

    def entropy(self) -> torch.Tensor:
        """Entropy per dimension (closed form)."""

        def pdf(v: torch.Tensor) -> torch.Tensor:
            return torch.exp(-0.5 * v * v) / math.sqrt(2 * math.pi)

        a, b = self._alpha, self._beta
        return (
            math.log(math.sqrt(2 * math.pi * math.e))
            + torch.log(self.scale * self._z)
            + (a * pdf(a) - b * pdf(b)) / (2 * self._z)
        )


class ConvEncoder(nn.Module):
    """LEXA's image encoder: 4 convs, kernel 4, stride 2, channels d, 2d, 4d, 8d, ELU.

    Input: normalised images (..., H, W, C) channels-last, as stored; 64x64 gives a 2x2x8d map,
    flattened to `out_dim` = 32d.
    """

    def __init__(self, shape: tuple[int, ...], depth: int = 32) -> None:
        super().__init__()
        height, width, channels = shape
        mods: list[nn.Module] = []
        size_in = channels
        for i in range(4):
            mods += [nn.Conv2d(size_in, depth * 2**i, 4, stride=2), nn.ELU(inplace=True)]
            size_in = depth * 2**i
            height, width = (height - 4) // 2 + 1, (width - 4) // 2 + 1
        if height < 1 or width < 1:
            raise ValueError(f"image shape {shape} is too small for the conv encoder")
        self.net = glorot_(nn.Sequential(*mods))
        self.shape = tuple(shape)
        self.out_dim = size_in * height * width

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        lead = x.shape[:-3]
        x = x.reshape(-1, *self.shape).permute(0, 3, 1, 2)
        return self.net(x).reshape(*lead, self.out_dim)


class ConvDecoder(nn.Module):
    """LEXA's image decoder: dense to a 1x1x32d map, then transposed convs with kernels 5, 5, 6,
    6 and stride 2 (channels 4d, 2d, d, C; ELU between). Output: the mean (..., 64, 64, C),
    channels-last, of a unit-variance Normal over normalised images; the last transposed conv
    runs in float32 under autocast."""

    KERNELS = (5, 5, 6, 6)

    def __init__(self, inp: int, shape: tuple[int, ...], depth: int = 32) -> None:
        super().__init__()
        height, width, channels = shape
        self.shape = tuple(shape)
        self.hidden = 32 * depth
        self.linear = nn.Linear(inp, self.hidden)
        sizes = [self.hidden, 4 * depth, 2 * depth, depth, channels]
        mods: list[nn.Module] = []
        side = 1
        for i, k in enumerate(self.KERNELS):
            if i < len(self.KERNELS) - 1:
                mods += [nn.ConvTranspose2d(sizes[i], sizes[i + 1], k, 2), nn.ELU(inplace=True)]
            else:
                mods.append(Float32ConvTranspose2d(sizes[i], sizes[i + 1], k, 2))
            side = (side - 1) * 2 + k
        if (side, side) != (height, width):
            raise ValueError(f"the conv decoder produces {side}x{side} images, not {shape}")
        self.net = nn.Sequential(*mods)
        glorot_(self)

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        lead = feat.shape[:-1]
        x = self.linear(feat).reshape(-1, self.hidden, 1, 1)
        x = self.net(x).permute(0, 2, 3, 1)
        return x.reshape(*lead, *self.shape)

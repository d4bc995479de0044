"""Optimisers and the optimiser step, written so that an update never waits on the device.

A step whose loss or gradient is not finite is skipped. Deciding that on the host would read a
device value twice per step (about 14 waits per update on a GPU). Instead the fused Adam kernel
receives the decision as a tensor (`found_inf`, the protocol `torch.amp.GradScaler` uses) and
skips the step on the device: parameters, moments and step count stay as they were.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch
from torch import nn


def adam(
    params: Iterable[nn.Parameter], lr: float, eps: float, weight_decay: float = 0.0
) -> torch.optim.Optimizer:
    """Adam with the original's decoupled weight decay: each step first multiplies every
    parameter by (1 - weight_decay), whatever the learning rate, then takes the Adam step.
    That is AdamW (whose factor is 1 - lr * its weight decay) with weight decay
    `weight_decay / lr`; fused: one kernel per step on CPU and GPU alike, able to skip a step
    on the device."""
    return torch.optim.AdamW(params, lr, eps=eps, weight_decay=weight_decay / lr, fused=True)


def optimizer_step(
    loss: torch.Tensor, opt: torch.optim.Optimizer, params: Iterable[nn.Parameter], clip: float
) -> torch.Tensor:
    """Backward, clip and step. Returns whether the step was applied, as a 0-dim bool tensor
    on the loss's device: a non-finite loss or gradient norm skips it."""
    opt.zero_grad(set_to_none=True)
    loss.backward()
    norm = nn.utils.clip_grad_norm_(list(params), clip)
    applied = torch.isfinite(loss) & torch.isfinite(norm)
    opt.found_inf = (~applied).float()  # read by the fused kernel, as GradScaler passes it
    try:
        opt.step()
    finally:
        del opt.found_inf
    opt.zero_grad(set_to_none=True)
    return applied


def load_optimizer_state(opt: torch.optim.Optimizer, saved: dict[str, Any]) -> None:
    """`opt.load_state_dict(saved)`: the saved moments and step counts, with `opt`'s settings.

    A state dict carries its optimiser's settings (learning rate, weight decay, the `fused`
    flag, ...), and loading it would put them back: a checkpoint written before the optimisers
    were fused would turn the fused kernel (and with it the skip on the device) off again, and
    one written before the decoupled weight decay (Adam, or AdamW scaled by the learning rate)
    would bring that decay back. The settings are the config's, which a resume checks.
    """
    groups = [
        {**now, "params": group["params"]}
        for group, now in zip(saved["param_groups"], opt.param_groups, strict=True)
    ]
    opt.load_state_dict({**saved, "param_groups": groups})

"""Device and precision choice: never assume a GPU, never fall back silently."""

from __future__ import annotations

import contextlib
import functools
from pathlib import Path

import torch
from torch import nn

from peg.errors import ConfigError


def pick_device(name: str) -> torch.device:
    """'auto' = CUDA when available, else CPU. Asking for 'cuda' without one is an error.
    Picking CUDA also turns on TF32 for its float32 products (`use_tf32`)."""
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError(
            "device 'cuda' requested but no CUDA device is available; use cpu or auto"
        )
    if name not in ("cpu", "cuda"):
        raise ConfigError(f"unknown device {name!r}; valid choices: auto, cpu, cuda")
    if name == "cuda":
        use_tf32()
    return torch.device(name)


def use_tf32() -> None:
    """float32 matrix products on CUDA in TF32 (10-bit mantissa inputs, float32 accumulation),
    as TensorFlow does by default since 2.4 and so the original did on Ampere and later GPUs;
    PyTorch's default is full float32 (its cuDNN convolutions are TF32 already). Only what runs
    outside bf16 autocast is float32: with `--precision fp32`, everything. Through
    `torch.set_float32_matmul_precision`, so torch's newer per-backend settings and its legacy
    flags agree (torch raises when a program mixes them)."""
    torch.set_float32_matmul_precision("high")


@functools.cache
def cpu_has_bf16() -> bool:
    """True when the CPU has native bf16 matrix units (AMX or AVX512-BF16)."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


def bf16_supported(device: torch.device) -> bool:
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    return cpu_has_bf16()


def resolve_precision(name: str, device: torch.device) -> str:
    """'auto' -> 'bf16' where the hardware supports it, else 'fp32'."""
    if name == "auto":
        return "bf16" if bf16_supported(device) else "fp32"
    if name not in ("fp32", "bf16"):
        raise ConfigError(f"unknown precision {name!r}; valid choices: auto, fp32, bf16")
    return name


def autocast(device: torch.device, precision: str) -> contextlib.AbstractContextManager:
    """bf16 autocast context for the model's forward passes, or a no-op for fp32."""
    if precision == "bf16":
        return torch.autocast(device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def dynamo_settings(config: object) -> dict[str, bool]:
    """The dynamo settings of `compile_objectives`, those that `config` (torch._dynamo.config)
    has: a torch without the second one (older releases) breaks the graph at the side effect
    instead, and that part runs eagerly."""
    settings = {
        # A graph that fails to compile falls back to eager instead of raising.
        "suppress_errors": True,
        # With recomputed rollouts, the actor's entropy leaves each checkpointed step through a
        # list (ActorCritic.imagine); the compiled backward recomputes without side effects.
        "skip_fwd_side_effects_in_bwd_under_checkpoint": True,
    }
    return {name: value for name, value in settings.items() if hasattr(config, name)}


def compile_objectives(*behaviours: nn.Module) -> None:
    """`torch.compile` each behaviour's `objective` (its imagined rollout, rewards and actor
    loss) as one graph, in place; parameters and checkpoints are unchanged. A graph that fails
    to compile runs eagerly. The dynamo settings below hold only while an objective runs."""
    settings = torch._dynamo.config.patch(**dynamo_settings(torch._dynamo.config))
    for behaviour in behaviours:
        behaviour.objective = settings(torch.compile(behaviour.objective, dynamic=False))

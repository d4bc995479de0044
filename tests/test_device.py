"""Device choice: CUDA only when asked for or available, and then TF32 for its float32 products."""

from __future__ import annotations

import pytest
import torch

from peg.device import pick_device
from peg.errors import ConfigError


@pytest.fixture
def matmul_precision():
    """torch's float32 matmul precision, full float32 during the test and restored after it."""
    saved = torch.get_float32_matmul_precision()
    torch.set_float32_matmul_precision("highest")
    yield torch.get_float32_matmul_precision
    torch.set_float32_matmul_precision(saved)


def test_picking_cuda_turns_on_tf32_and_the_cpu_leaves_it(matmul_precision, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert pick_device("auto") == pick_device("cpu") == torch.device("cpu")
    assert matmul_precision() == "highest"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert pick_device("auto") == torch.device("cuda")
    assert matmul_precision() == "high"
    assert torch.backends.cuda.matmul.fp32_precision == "tf32"
    assert torch.backends.cuda.matmul.allow_tf32  # the legacy flag agrees


def test_unknown_or_missing_devices_are_named_with_the_choices(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ConfigError, match=r"'cuda' requested.*cpu or auto"):
        pick_device("cuda")
    with pytest.raises(ConfigError, match=r"'tpu'.*auto, cpu, cuda"):
        pick_device("tpu")

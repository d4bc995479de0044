"""Device choice: CUDA only when asked for or available, and then TF32 for its float32 products."""

from __future__ import annotations

import pytest
import torch

from peg.device import pick_device
from peg.errors import ConfigError

MATMUL = torch.backends.cuda.matmul
HAS_NEW_API = hasattr(MATMUL, "fp32_precision")


@pytest.fixture
def tf32_setting():
    """The TF32 settings of CUDA products and convolutions, off during the test and restored
    after it."""
    if HAS_NEW_API:
        owners = [(MATMUL, "fp32_precision"), (torch.backends.cudnn.conv, "fp32_precision")]
    else:
        owners = [(MATMUL, "allow_tf32"), (torch.backends.cudnn, "allow_tf32")]
    saved = [getattr(owner, name) for owner, name in owners]
    for owner, name in owners:  # start from full float32, whatever ran before
        setattr(owner, name, "ieee" if HAS_NEW_API else False)
    yield lambda: tuple(getattr(owner, name) for owner, name in owners)
    for (owner, name), value in zip(owners, saved, strict=True):
        setattr(owner, name, value)


def test_picking_cuda_turns_on_tf32_and_the_cpu_leaves_it(tf32_setting, monkeypatch):
    before = tf32_setting()
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert pick_device("auto") == pick_device("cpu") == torch.device("cpu")
    assert tf32_setting() == before
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert pick_device("auto") == torch.device("cuda")
    assert tf32_setting() == (("tf32", "tf32") if HAS_NEW_API else (True, True))


def test_unknown_or_missing_devices_are_named_with_the_choices(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ConfigError, match=r"'cuda' requested.*cpu or auto"):
        pick_device("cuda")
    with pytest.raises(ConfigError, match=r"'tpu'.*auto, cpu, cuda"):
        pick_device("tpu")

"""Shared fixtures: a tiny agent on the real Point Maze."""

from __future__ import annotations

import os
import signal

# As `import peg` does, before torch loads libgomp: its default spin-wait makes small ops several
# times slower when the cores are shared (in-process tests ran 4x slower than `peg train`).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np
import pytest
import torch

from peg.agent import Agent, obs_spec
from peg.config import base_config
from peg.envs.registry import make_env


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--device",
        default="cpu",
        choices=("cpu", "cuda"),
        help="device of the tests marked `device` (the others run on the CPU)",
    )


def pytest_configure(config: pytest.Config) -> None:
    # A suite started in the background by a shell without job control has SIGINT ignored, and
    # so would every `peg train` it starts (children inherit an ignored signal, not a handler):
    # the tests that stop one with SIGINT need the default back.
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if config.getoption("--device") == "cuda" and not torch.cuda.is_available():
        raise pytest.UsageError("--device cuda: no CUDA device is available")


@pytest.fixture
def device(request: pytest.FixtureRequest) -> torch.device:
    """The --device option in a test marked `device`, else the CPU."""
    if request.node.get_closest_marker("device") is None:
        return torch.device("cpu")
    return torch.device(request.config.getoption("--device"))


@pytest.fixture
def debug_cfg():
    cfg = base_config("pointmaze", ("debug",))
    cfg.progress = False
    return cfg


@pytest.fixture
def maze():
    return make_env("pointmaze")


@pytest.fixture
def agent(debug_cfg, maze, device):
    torch.manual_seed(0)
    return Agent(obs_spec(maze), debug_cfg, device, "fp32")


@pytest.fixture
def batch(debug_cfg, device):
    rng = np.random.default_rng(0)
    b, t = debug_cfg.batch, debug_cfg.seq_len
    is_first = np.zeros((b, t), bool)
    is_first[:, 0] = True
    return {
        "obs": torch.as_tensor(
            rng.uniform(-0.5, 9.5, (b, t, 2)), dtype=torch.float32, device=device
        ),
        "action": torch.as_tensor(
            rng.uniform(-1, 1, (b, t, 2)), dtype=torch.float32, device=device
        ),
        "is_first": torch.as_tensor(is_first, device=device),
    }

"""The optimiser step decides on the device: skipped steps change nothing, and an update reads
the device once."""

from __future__ import annotations

import collections
import copy

import pytest
import torch
from torch.overrides import TorchFunctionMode

from peg.agent import Agent
from peg.optim import adam, load_optimizer_state, optimizer_step

# Tensor methods that copy a value to the host; on a GPU each one waits for the device.
HOST_READS = {
    torch.Tensor.item,
    torch.Tensor.tolist,
    torch.Tensor.numpy,
    torch.Tensor.cpu,
    torch.Tensor.__bool__,
    torch.Tensor.__int__,
    torch.Tensor.__float__,
    torch.Tensor.__index__,
}


class HostReads(TorchFunctionMode):
    """Counts the calls of `HOST_READS` made inside the mode."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: collections.Counter[str] = collections.Counter()

    def __torch_function__(self, func, types, args=(), kwargs=None):
        if func in HOST_READS:
            self.calls[func.__name__] += 1
        return func(*args, **(kwargs or {}))


@pytest.mark.device
def test_an_update_reads_the_device_once_for_its_metrics(agent, batch):
    agent.train_step(batch)
    with HostReads() as reads:
        metrics = agent.train_step(batch)
    # The one read is the single copy of all metrics (`_as_floats`).
    assert dict(reads.calls) == {"tolist": 1}
    assert metrics["wm/skipped"] == 0.0 and metrics["explorer/skipped"] == 0.0


@pytest.mark.device
def test_an_update_never_synchronises_with_the_gpu_before_its_metrics(
    agent, batch, device, monkeypatch
):
    """`HostReads` sees only Python-level reads; CUDA's own sync check sees every wait (a
    device-to-host copy, `.nonzero()`, a synchronising kernel): under
    `set_sync_debug_mode("error")` an update runs through to its metrics, which are copied
    after the mode is left."""
    if device.type != "cuda":
        pytest.skip("a CUDA check (run with --device cuda)")
    import peg.agent

    as_floats, pending = peg.agent._as_floats, {}

    def deferred(metrics):
        pending.update(metrics)
        return {}

    agent.train_step(batch)  # the first update's lazy set-up may wait once
    monkeypatch.setattr(peg.agent, "_as_floats", deferred)
    torch.cuda.set_sync_debug_mode("error")
    try:
        agent.train_step(batch)
    finally:
        torch.cuda.set_sync_debug_mode("default")
    metrics = as_floats(pending)
    assert metrics["wm/skipped"] == 0.0 and metrics["explorer/skipped"] == 0.0


def _net_and_data(device: torch.device) -> tuple[torch.nn.Module, torch.Tensor]:
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.ELU(), torch.nn.Linear(8, 1))
    return net.to(device), torch.randn(16, 4).to(device)


def _state(net: torch.nn.Module, opt: torch.optim.Optimizer) -> list[torch.Tensor]:
    moments = [t for s in opt.state.values() for t in s.values()]
    return [p.detach().clone() for p in net.parameters()] + [t.clone() for t in moments]


@pytest.mark.device
@pytest.mark.parametrize("weight_decay", [0.0, 1e-6])  # Adam, AdamW
def test_a_non_finite_step_changes_nothing_and_later_steps_match(weight_decay, device):
    net, x = _net_and_data(device)
    ref = copy.deepcopy(net)
    opt = adam(net.parameters(), 1e-2, eps=1e-5, weight_decay=weight_decay)
    ref_opt = adam(ref.parameters(), 1e-2, eps=1e-5, weight_decay=weight_decay)
    for model, o in ((net, opt), (ref, ref_opt)):
        assert optimizer_step(model(x).pow(2).mean(), o, model.parameters(), 100.0)
    before = _state(net, opt)
    for bad in (float("nan"), float("inf")):
        applied = optimizer_step(net(x * bad).pow(2).mean(), opt, net.parameters(), 100.0)
        assert applied.dtype == torch.bool and not applied
        assert all(torch.equal(a, b) for a, b in zip(before, _state(net, opt), strict=True))
    # The skipped steps left no trace: the next step is the one the reference takes.
    for model, o in ((net, opt), (ref, ref_opt)):
        optimizer_step(model(x).pow(2).mean(), o, model.parameters(), 100.0)
    after, want = _state(net, opt), _state(ref, ref_opt)
    assert all(torch.equal(a, b) for a, b in zip(after, want, strict=True))


@pytest.mark.device
def test_a_state_saved_by_an_unfused_optimiser_loads_fused(device):
    net, x = _net_and_data(device)
    old = torch.optim.Adam(net.parameters(), 1e-2, eps=1e-5)  # as checkpoints were written
    net(x).pow(2).mean().backward()
    old.step()
    opt = adam(net.parameters(), 1e-2, eps=1e-5)
    load_optimizer_state(opt, old.state_dict())
    assert all(group["fused"] for group in opt.param_groups)
    assert not optimizer_step(net(x * float("nan")).sum(), opt, net.parameters(), 100.0)
    assert optimizer_step(net(x).pow(2).mean(), opt, net.parameters(), 100.0)
    assert float(next(iter(opt.state.values()))["step"]) == 2.0


@pytest.mark.device
def test_the_slow_critic_schedule_survives_a_checkpoint(agent, batch, debug_cfg, device):
    for _ in range(3):
        agent.train_step(batch)
    restored = Agent(agent.spec, debug_cfg, device, "fp32")
    restored.load_full_state(agent.full_state())
    for part in ("achiever", "explorer"):
        ac = getattr(restored, part).ac
        assert ac.host_updates == int(ac.updates) == 3

"""`compile = True`: the compiled networks compute what the eager ones do, and an update runs."""

from __future__ import annotations

import pytest
import torch

from peg.agent import Agent, obs_spec
from peg.bench import synthetic_batch
from peg.device import compile_networks


@pytest.mark.slow
def test_compiled_agent_matches_eager_and_trains(debug_cfg, maze):
    debug_cfg.precision = "fp32"
    spec = obs_spec(maze)
    eager = Agent(spec, debug_cfg, torch.device("cpu"), "fp32")
    compiled = Agent(spec, debug_cfg, torch.device("cpu"), "fp32")
    compiled.load_state_dict(eager.state_dict())
    assert compile_networks(compiled) > 10
    assert compiled.state_dict().keys() == eager.state_dict().keys()  # checkpoints unchanged
    batch = synthetic_batch(debug_cfg, maze, torch.device("cpu"))

    losses = []
    for agent in (eager, compiled):
        torch.manual_seed(0)  # the RSSM's samples are drawn outside the compiled networks
        loss, post, _ = agent.wm.loss(batch)
        losses.append((loss.detach(), post.feat().detach()))
    torch.testing.assert_close(losses[1][0], losses[0][0], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(losses[1][1], losses[0][1], rtol=1e-4, atol=1e-4)

    before = [p.detach().clone() for p in compiled.parameters()]
    metrics = compiled.train_step(batch)
    assert all(torch.isfinite(torch.tensor(v)) for v in metrics.values())
    assert metrics["wm/skipped"] == 0.0
    assert torch._dynamo.utils.counters["stats"]["unique_graphs"] > 10  # really compiled
    changed = [not torch.equal(a, p) for a, p in zip(before, compiled.parameters(), strict=True)]
    assert sum(changed) > len(changed) // 2

"""`compile = True`: each behaviour's objective is one compiled graph that computes what the
eager one does (rollouts kept or recomputed), and an update with it trains."""

from __future__ import annotations

import pytest
import torch
import torch._inductor.config as inductor_config

from peg.agent import Agent, obs_spec
from peg.behavior.actor_critic import frozen
from peg.behavior.explorer import Disagreement
from peg.bench import synthetic_batch


@pytest.mark.slow
@pytest.mark.device
@pytest.mark.parametrize("recompute", [False, True], ids=["kept", "recomputed"])
def test_compiled_objectives_match_eager_and_train(debug_cfg, maze, monkeypatch, recompute, device):
    # Inductor draws its own random numbers unless told to call torch's generator. (A
    # monkeypatched inductor setting does not survive its undo: the config module deletes it.)
    with inductor_config.patch(fallback_random=True):
        _check_compiled(debug_cfg, maze, monkeypatch, recompute, device)


def _check_compiled(debug_cfg, maze, monkeypatch, recompute: bool, device: torch.device) -> None:
    torch._dynamo.reset()
    counters = torch._dynamo.utils.counters
    counters.clear()
    debug_cfg.behavior.horizon = 2  # the graph unrolls the rollout: shorter compiles faster
    debug_cfg.behavior.recompute_rollouts = recompute
    spec = obs_spec(maze)
    eager = Agent(spec, debug_cfg, device, "fp32")
    debug_cfg.compile = True
    compiled = Agent(spec, debug_cfg, device, "fp32")
    compiled.load_state_dict(eager.state_dict())
    assert compiled.state_dict().keys() == eager.state_dict().keys()  # checkpoints unchanged
    batch = synthetic_batch(debug_cfg, maze, device)

    results = []
    for agent in (eager, compiled):
        torch.manual_seed(0)
        _, post, _ = agent.wm.loss(batch)
        start = post.detach().map(lambda x: x.reshape(-1, x.shape[-1]))
        goal = agent.encode_goal(batch["obs"].flatten(0, 1))
        # The disagreement reward in three chunks, as at large sizes.
        rows = -(-debug_cfg.behavior.horizon * start.stoch.shape[0] // 3)
        b = debug_cfg.behavior
        chunk = b.ensemble * (b.units * b.layers + debug_cfg.model.stoch) * rows
        monkeypatch.setattr(Disagreement, "CHUNK_ELEMENTS", chunk)
        with frozen(agent.wm, agent.achiever.distance, agent.explorer.disagreement):
            achieved = agent.achiever.objective(agent.wm, start, goal)
            explored = agent.explorer.objective(agent.wm, start)
        (achieved.actor_loss + explored.actor_loss).backward()
        grads = [ac.actor[0].weight.grad.clone() for ac in (agent.achiever.ac, agent.explorer.ac)]
        results.append((achieved.actor_loss, achieved.returns, explored.actor_loss, *grads))
    for got, want in zip(results[1], results[0], strict=True):
        torch.testing.assert_close(got.detach(), want.detach(), rtol=1e-4, atol=1e-5)
    # Really compiled: one whole graph per objective, no graph break.
    assert counters["stats"]["unique_graphs"] == 2 and not counters["graph_break"]

    before = [p.detach().clone() for p in compiled.parameters()]
    for _ in range(2):
        train_metrics = compiled.train_step(batch)
        assert all(torch.isfinite(torch.tensor(v)) for v in train_metrics.values())
        assert not any(v for k, v in train_metrics.items() if k.endswith("/skipped"))
    assert counters["stats"]["unique_graphs"] == 2  # updates do not recompile
    assert not torch._dynamo.config.suppress_errors  # set only while an objective runs
    changed = [not torch.equal(a, p) for a, p in zip(before, compiled.parameters(), strict=True)]
    assert sum(changed) > len(changed) // 2


def test_dynamo_settings_leave_out_what_this_torch_lacks():
    """Older torch releases lack the checkpoint side-effect setting; patching a setting that
    does not exist raises, so it is only passed where it exists."""
    from types import SimpleNamespace

    from peg.device import dynamo_settings

    old = SimpleNamespace(suppress_errors=False)
    assert dynamo_settings(old) == {"suppress_errors": True}
    new = SimpleNamespace(suppress_errors=False, skip_fwd_side_effects_in_bwd_under_checkpoint=0)
    assert len(dynamo_settings(new)) == 2
    with torch._dynamo.config.patch(**dynamo_settings(torch._dynamo.config)):
        assert torch._dynamo.config.suppress_errors

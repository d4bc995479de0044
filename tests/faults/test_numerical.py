"""Non-finite losses or gradients skip the update, are counted, and stop a failing run."""

from __future__ import annotations

import pytest
import torch
from faultkit import TALLY, peg, train_args

from peg.errors import NumericalFaultError
from peg.run.trainer import Trainer


@pytest.mark.device
def test_nan_batch_skips_world_model_update(agent, batch):
    batch["obs"][0, 3, 0] = float("nan")
    before = {n: p.detach().clone() for n, p in agent.wm.named_parameters()}
    metrics = agent.train_step(batch)
    assert metrics["wm/skipped"] == 1.0
    assert all(torch.equal(before[n], p) for n, p in agent.wm.named_parameters())
    assert all(torch.isfinite(p).all() for p in agent.parameters())


def test_run_stops_after_consecutive_faults_without_overwriting_checkpoint(debug_cfg, tmp_path):
    debug_cfg.logdir = str(tmp_path / "run")
    debug_cfg.steps = 400
    trainer = Trainer(debug_cfg)
    trainer.train()
    ckpts = sorted((tmp_path / "run" / "checkpoints").glob("ckpt-*.pt"))
    saved = {p.name: p.read_bytes() for p in ckpts}

    debug_cfg.steps = 2000
    debug_cfg.max_faults = 3
    trainer = Trainer(debug_cfg)

    def poisoned(recent: bool) -> dict[str, float]:
        return {"wm/loss": float("nan"), "wm/skipped": 1.0}

    trainer.train_batch = poisoned
    with pytest.raises(NumericalFaultError, match="3 consecutive updates"):
        trainer.train()
    TALLY["numerical faults injected"] += 3
    after = sorted((tmp_path / "run" / "checkpoints").glob("ckpt-*.pt"))
    assert {p.name: p.read_bytes() for p in after} == saved


def test_diverging_run_stops_with_one_line_and_exit_2(tmp_path):
    """No hook needed: a learning rate of 1e30 makes every update non-finite."""
    logdir = tmp_path / "run"
    out = peg(*train_args(logdir, 400, "--model.lr", "1e30", "--max-faults", "2"))
    assert out.returncode == 2, out.stderr
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in out.stderr, out.stderr
    assert lines[0].startswith("peg: error: 2 consecutive updates had non-finite losses")
    assert "stopped without saving, no checkpoint had been written yet" in lines[0]
    assert not list(logdir.glob("checkpoints/ckpt-*"))
    TALLY["numerical faults injected"] += 2

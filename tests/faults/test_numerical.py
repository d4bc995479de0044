"""Non-finite losses or gradients skip the update, are counted, and stop a failing run."""

from __future__ import annotations

import pytest
import torch

from peg.errors import NumericalFaultError
from peg.run.trainer import Trainer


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
    after = sorted((tmp_path / "run" / "checkpoints").glob("ckpt-*.pt"))
    assert {p.name: p.read_bytes() for p in after} == saved

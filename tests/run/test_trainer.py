"""The training loop's schedule: updates interleaved with the env steps that owe them, and the
replay windows they train on."""

from __future__ import annotations

import numpy as np
import torch

from peg.replay import Replay
from peg.run.trainer import Trainer, to_batch


def _owed(cfg, steps: int) -> int:
    """Today's formula: pretraining after prefill, then one update per `train_every` steps."""
    return 0 if steps < cfg.prefill else cfg.pretrain + (steps - cfg.prefill) // cfg.train_every


def test_updates_run_inside_the_batch_at_most_one_lockstep_step_late(debug_cfg, tmp_path):
    cfg = debug_cfg
    cfg.logdir, cfg.steps, cfg.prefill, cfg.train_every = str(tmp_path / "run"), 200, 100, 5
    trainer = Trainer(cfg)
    taken = {"steps": 0}
    for env in trainer.envs:  # count the training envs' steps, evaluation's are apart

        def step(action, real=env.step):
            taken["steps"] += 1
            return real(action)

        env.step = step
    at_update, on_disk = [], []
    real_update = trainer.update

    def update():
        at_update.append(taken["steps"])
        on_disk.append(trainer.env_steps)
        return real_update()

    trainer.update = update
    trainer.train()
    n = cfg.envs
    assert trainer.env_steps == taken["steps"] == 200
    assert trainer.updates == len(at_update) == _owed(cfg, 200) == 3 + 20
    for u, steps in enumerate(at_update, start=1):
        assert _owed(cfg, steps) >= u, (u, steps)  # owed when it ran
        assert _owed(cfg, steps - n) < u, (u, steps)  # not owed one lockstep step earlier
    # The pretraining ran after the prefill batch, every other update while the episodes
    # whose steps it is owed were being collected.
    assert at_update[:3] == on_disk[:3] == [100] * 3
    assert all(disk < steps for disk, steps in zip(on_disk[3:], at_update[3:], strict=True))


def test_training_windows_start_fresh(agent, debug_cfg):
    """Windows starting inside an episode are marked is_first, so the world model starts them
    from a fresh state: their first action (the one that led into row 0) changes nothing."""
    replay = Replay(10_000)
    rng = np.random.default_rng(0)
    for _ in range(3):
        rows = 51
        is_first = np.zeros(rows, bool)
        is_first[0] = True
        replay.add(
            {
                "state": rng.uniform(-0.5, 9.5, (rows, 2)).astype(np.float32),
                "action": rng.uniform(-1, 1, (rows, 2)).astype(np.float32),
                "is_first": is_first,
                "goal": np.zeros(2, np.float32),
            }
        )
    sample = replay.sample(debug_cfg.batch, debug_cfg.seq_len, rng=rng)
    batch = to_batch(sample, "state", torch.device("cpu"))
    assert batch["is_first"][:, 0].all() and not batch["is_first"][:, 1:].any()
    assert batch["action"][:, 0].abs().sum() > 0  # the stored action is kept in the batch
    losses = []
    for first_action in (batch["action"][:, 0], -batch["action"][:, 0]):
        batch["action"][:, 0] = first_action
        torch.manual_seed(0)
        with torch.no_grad():
            loss, post, _ = agent.wm.loss(batch)
        losses.append((loss, post.deter))
    assert torch.equal(losses[0][0], losses[1][0]) and torch.equal(losses[0][1], losses[1][1])

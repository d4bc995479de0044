"""Two fresh runs with the same seed write the same metrics and the same episodes."""

from __future__ import annotations

import numpy as np
from faultkit import TALLY, episode_arrays, episode_files, peg, stable, train_args

from peg.run.logger import read_metrics


def test_same_seed_gives_identical_metrics_and_episodes(reference_run, tmp_path):
    """Bitwise: on CPU nothing in a run is nondeterministic (every RNG is seeded and
    checkpointed, dicts keep insertion order, the thread count is fixed). Only the wall-clock
    keys (time/..., fps/...) are left out of the comparison; no tolerance is used."""
    out = peg(*train_args(tmp_path / "run"))
    assert out.returncode == 0, out.stderr
    ours = read_metrics(tmp_path / "run" / "metrics.jsonl")
    ref = read_metrics(reference_run / "metrics.jsonl")
    assert len(ref) >= 5 and any("eval/success_mean" in e for e in ref)
    assert stable(ours) == stable(ref)
    for a, b in zip(episode_files(tmp_path / "run"), episode_files(reference_run), strict=True):
        ea, eb = episode_arrays(a), episode_arrays(b)
        assert ea.keys() == eb.keys() and all(np.array_equal(ea[k], eb[k]) for k in ea)
    TALLY["determinism: metrics events compared"] += len(ref)
    TALLY["determinism: episodes compared"] += len(episode_files(reference_run))

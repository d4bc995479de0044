"""Tests of the episode replay store (peg.replay)."""

from __future__ import annotations

import logging
import re
import time
from pathlib import Path

import numpy as np
import pytest

from peg.replay import Replay, is_per_episode_key

D, A = 3, 2


def state_episode(steps: int, tag: int = 0, goal: bool = True) -> dict[str, np.ndarray]:
    """Episode of ``steps`` transitions (steps + 1 rows); ``state[t, 0]`` is t, ``tag`` the id."""
    rows = steps + 1
    state = np.zeros((rows, D), dtype=np.float32)
    state[:, 0] = np.arange(rows)
    state[:, 1] = tag
    action = np.ones((rows, A), dtype=np.float32)
    action[0] = 0
    is_first = np.zeros(rows, dtype=bool)
    is_first[0] = True
    ep = {
        "state": state,
        "action": action,
        "success": np.zeros(rows, dtype=bool),
        "is_first": is_first,
        "tag": np.full(rows, tag, dtype=np.int32),
    }
    if goal:
        ep["goal"] = np.full(D, tag, dtype=np.float32)
    return ep


def image_episode(steps: int, tag: int = 0) -> dict[str, np.ndarray]:
    rows = steps + 1
    image = np.zeros((rows, 64, 64, 3), dtype=np.uint8)
    image[:, 0, 0, 0] = np.arange(rows) % 256
    image[:, 0, 0, 1] = tag
    return {
        "image": image,
        "action": np.zeros((rows, A), dtype=np.float32),
        "is_first": np.arange(rows) == 0,
        "goal_image": np.full((64, 64, 3), tag, dtype=np.uint8),
    }


def test_goal_prefix_rule():
    assert is_per_episode_key("goal") and is_per_episode_key("goal_image")
    assert not is_per_episode_key("state") and not is_per_episode_key("subgoal")


def test_sample_shapes_state():
    r = Replay(1000)
    for i in range(5):
        r.add(state_episode(20, tag=i))
    out = r.sample(4, 7)
    assert set(out) == {"state", "action", "success", "is_first", "tag", "goal"}
    assert out["state"].shape == (4, 7, D) and out["state"].dtype == np.float32
    assert out["action"].shape == (4, 7, A)
    assert out["success"].shape == (4, 7) and out["success"].dtype == bool
    assert out["tag"].dtype == np.int32
    assert out["goal"].shape == (4, D) and out["goal"].dtype == np.float32
    # The goal belongs to the episode the window came from.
    np.testing.assert_array_equal(out["goal"][:, 0], out["tag"][:, 0].astype(np.float32))


def test_every_window_starts_a_sequence():
    """As the original's replay: is_first[0] is set on every sampled window, uniform or recent,
    also where the window starts inside an episode; the stored episodes keep their rows."""
    r = Replay(1000)
    for i in range(5):
        r.add(state_episode(20, tag=i))
    for recent in (None, 2):
        out = r.sample(200, 6, rng=np.random.default_rng(0), recent=recent)
        assert (out["state"][:, 0, 0] > 0).any()  # windows that start inside an episode
        assert out["is_first"][:, 0].all() and not out["is_first"][:, 1:].any()
    assert all(ep["is_first"].sum() == 1 for ep in r.episodes())


def test_sample_shapes_image_uint8_and_float64_downcast():
    r = Replay(1000)
    ep = image_episode(10, tag=3)
    ep["action"] = ep["action"].astype(np.float64)
    r.add(ep)
    stored = next(r.episodes())
    assert stored["image"].dtype == np.uint8 and stored["action"].dtype == np.float32
    assert not stored["image"].flags.writeable
    out = r.sample(2, 5)
    assert out["image"].shape == (2, 5, 64, 64, 3) and out["image"].dtype == np.uint8
    assert out["goal_image"].shape == (2, 64, 64, 3) and out["goal_image"].dtype == np.uint8
    assert out["action"].dtype == np.float32
    assert (out["goal_image"] == 3).all()


def test_add_copies_input():
    r = Replay(100)
    ep = state_episode(5)
    r.add(ep)
    ep["state"][:] = -1
    assert next(r.episodes())["state"][0, 0] == 0


def test_per_episode_goal_is_stored_once():
    steps = 50
    once = Replay(10_000)
    once.add(state_episode(steps))
    per_step = Replay(10_000)
    ep = state_episode(steps, goal=False)
    ep["target"] = np.zeros((steps + 1, D), dtype=np.float32)  # same goal, repeated per step
    per_step.add(ep)
    base = sum(a.nbytes for a in state_episode(steps, goal=False).values())
    assert once.bytes_per_step() == pytest.approx((base + D * 4) / steps)
    assert per_step.bytes_per_step() == pytest.approx((base + (steps + 1) * D * 4) / steps)
    assert once.bytes_per_step() < per_step.bytes_per_step()
    # uint8 images: 64*64*3 bytes per row, nothing upcast.
    img = Replay(10_000)
    img.add(image_episode(steps))
    expected = (steps + 1) * (64 * 64 * 3 + A * 4 + 1) + 64 * 64 * 3
    assert img.bytes_per_step() == pytest.approx(expected / steps)


def test_windows_are_consecutive_and_inside_one_episode():
    r = Replay(10_000)
    lengths = [3, 9, 4, 15, 6, 30]
    for i, n in enumerate(lengths):
        r.add(state_episode(n, tag=i))
    out = r.sample(500, 5, rng=np.random.default_rng(1))
    t = out["state"][..., 0]
    tags = out["tag"]
    assert (np.diff(t, axis=1) == 1).all()  # consecutive rows
    assert (tags == tags[:, :1]).all()  # one episode per window
    rows = np.array(lengths)[tags[:, 0]] + 1
    assert (t[:, -1] < rows).all() and (t[:, 0] >= 0).all()
    assert 0 not in tags  # 4 rows: too short for a 5-row window
    # An episode of exactly 5 rows has one window, starting at row 0.
    r2 = Replay(100)
    r2.add(state_episode(4, tag=7))
    out2 = r2.sample(10, 5)
    np.testing.assert_array_equal(out2["state"][..., 0], np.tile(np.arange(5), (10, 1)))
    assert out2["is_first"][:, 0].all() and not out2["is_first"][:, 1:].any()


def test_short_episodes_skipped_and_clear_error():
    r = Replay(1000)
    r.add(state_episode(3, tag=0))  # 4 rows
    r.add(state_episode(10, tag=1))  # 11 rows
    out = r.sample(50, 6)
    assert (out["tag"] == 1).all()
    with pytest.raises(ValueError, match="12 rows"):
        r.sample(1, 12)
    with pytest.raises(ValueError, match="empty"):
        Replay(10).sample(1, 1)
    # Only the recent one is too short.
    r.add(state_episode(2, tag=2))
    with pytest.raises(ValueError, match="most recent"):
        r.sample(1, 6, recent=1)


def test_recent_sampling_only_last_k():
    r = Replay(100_000)
    for i in range(20):
        r.add(state_episode(10 + i, tag=i))
    out = r.sample(400, 4, recent=3, rng=np.random.default_rng(0))
    assert set(np.unique(out["tag"])) == {17, 18, 19}
    assert set(np.unique(out["goal"][:, 0])) == {17.0, 18.0, 19.0}
    # recent larger than the store means everything.
    out = r.sample(2000, 4, recent=1000, rng=np.random.default_rng(0))
    assert len(np.unique(out["tag"])) == 20
    assert [int(e["tag"][0]) for e in r.episodes(last=2)] == [18, 19]


def test_eviction_oldest_first_and_counts():
    r = Replay(capacity_steps=25)
    for i in range(6):
        r.add(state_episode(10, tag=i))
        assert r.num_steps <= 25
    assert r.num_episodes == 2 and r.num_steps == 20
    assert [int(e["tag"][0]) for e in r.episodes()] == [4, 5]
    assert r.total_episodes == 6 and r.total_steps == 60
    r.add(state_episode(5, tag=6))  # 25 steps fit exactly
    assert [int(e["tag"][0]) for e in r.episodes()] == [4, 5, 6] and r.num_steps == 25
    r.add(state_episode(1, tag=7))
    assert [int(e["tag"][0]) for e in r.episodes()] == [5, 6, 7] and r.num_steps == 16
    assert r.bytes_per_step() > 0


def test_capacity_smaller_than_one_episode_keeps_newest():
    r = Replay(capacity_steps=5)
    r.add(state_episode(10, tag=0))
    assert r.num_episodes == 1 and r.num_steps == 10
    r.add(state_episode(12, tag=1))
    assert [int(e["tag"][0]) for e in r.episodes()] == [1]
    assert r.sample(3, 13)["state"].shape == (3, 13, D)


def test_many_evictions_compaction_keeps_order():
    r = Replay(capacity_steps=30)
    for i in range(5000):
        r.add(state_episode(1 + i % 4, tag=i))
    tags = [int(e["tag"][0]) for e in r.episodes()]
    assert tags == list(range(tags[0], 5000)) and sum(1 + t % 4 for t in tags) == r.num_steps
    out = r.sample(200, 2, recent=2)
    assert set(np.unique(out["tag"])) <= {4998, 4999}


def test_key_set_mismatch_raises():
    r = Replay(100)
    r.add(state_episode(5))
    bad = state_episode(5)
    del bad["success"]
    bad["reward"] = np.zeros(6, dtype=np.float32)
    with pytest.raises(ValueError, match=r"missing \['success'\], unexpected \['reward'\]"):
        r.add(bad)
    wrong_shape = state_episode(5)
    wrong_shape["state"] = np.zeros((6, D + 1), dtype=np.float32)
    with pytest.raises(ValueError, match="'state'"):
        r.add(wrong_shape)
    ragged = state_episode(5)
    ragged["action"] = ragged["action"][:-1]
    with pytest.raises(ValueError, match="'action' has 5"):
        r.add(ragged)
    assert r.num_episodes == 1 and r.total_episodes == 1


def test_same_seed_same_samples():
    def build(seed):
        r = Replay(1000, seed=seed)
        for i in range(8):
            r.add(state_episode(5 + 3 * i, tag=i))
        return r

    a, b, c = build(3), build(3), build(4)
    sa, sb, sc = a.sample(16, 4), b.sample(16, 4), c.sample(16, 4)
    for k in sa:
        np.testing.assert_array_equal(sa[k], sb[k])
    assert not np.array_equal(sa["state"], sc["state"])
    g1, g2 = np.random.default_rng(9), np.random.default_rng(9)
    np.testing.assert_array_equal(a.sample(8, 3, rng=g1)["state"], c.sample(8, 3, rng=g2)["state"])


def test_sampling_uniform_over_windows():
    r = Replay(10_000, seed=5)
    lengths = [4, 10, 25, 60]  # rows 5, 11, 26, 61
    for i, n in enumerate(lengths):
        r.add(state_episode(n, tag=i))
    T = 5
    draws = 60_000
    out = r.sample(draws, T)
    # Window id = offset of episode windows + start row.
    windows = np.array([n + 1 - T + 1 for n in lengths])
    offset = np.concatenate([[0], np.cumsum(windows)[:-1]])
    ids = offset[out["tag"][:, 0]] + out["state"][:, 0, 0].astype(int)
    counts = np.bincount(ids, minlength=windows.sum())
    assert len(counts) == windows.sum()
    expected = draws / windows.sum()
    chi2 = ((counts - expected) ** 2 / expected).sum()
    dof = windows.sum() - 1  # 97
    assert chi2 < dof + 6 * np.sqrt(2 * dof)  # ~6 sigma, loose
    # Episode shares follow the window counts (not uniform over episodes).
    share = np.bincount(out["tag"][:, 0], minlength=4) / draws
    np.testing.assert_allclose(share, windows / windows.sum(), atol=0.01)


# ------------------------------------------------------------------------------ on disk
def _files(d: Path, pattern: str = "*") -> list[str]:
    return sorted(p.name for p in d.glob(pattern))


def test_files_written_atomically_and_never_deleted(tmp_path):
    r = Replay(capacity_steps=15, directory=tmp_path)
    for i in range(4):
        r.add(state_episode(7 + i, tag=i))
    assert _files(tmp_path) == [
        "ep-00000000-7.npz",
        "ep-00000001-8.npz",
        "ep-00000002-9.npz",
        "ep-00000003-10.npz",
    ]
    assert r.num_episodes == 1  # evicted in memory only
    with np.load(tmp_path / "ep-00000001-8.npz") as f:
        np.testing.assert_array_equal(f["state"], state_episode(8, tag=1)["state"])
        assert f["goal"].shape == (D,)


def test_episode_is_complete_in_its_temp_file_before_the_rename(tmp_path, monkeypatch):
    """At the episode-write fault point (written and synced, not yet renamed) the episode is
    whole in `<name>.tmp` and its final name does not exist; after `add` only the final is."""
    from peg import faults

    seen = []

    def at_point(name: str) -> None:
        assert name == "episode-write"
        final = tmp_path / "ep-00000001-6.npz"
        temp = tmp_path / "ep-00000001-6.npz.tmp"
        seen.append((final.exists(), temp.exists()))
        with np.load(temp) as f:
            np.testing.assert_array_equal(f["state"], state_episode(6, tag=1)["state"])

    r = Replay(capacity_steps=100, directory=tmp_path)
    r.add(state_episode(5, tag=0))
    monkeypatch.setattr(faults, "point", at_point)
    r.add(state_episode(6, tag=1))
    assert seen == [(False, True)]
    assert _files(tmp_path) == ["ep-00000000-5.npz", "ep-00000001-6.npz"]


def _assert_same_contents(a: Replay, b: Replay) -> None:
    ea, eb = list(a.episodes()), list(b.episodes())
    assert len(ea) == len(eb)
    for x, y in zip(ea, eb, strict=True):
        assert x.keys() == y.keys()
        for k in x:
            assert x[k].dtype == y[k].dtype
            np.testing.assert_array_equal(x[k], y[k])
    for attr in ("num_episodes", "num_steps", "total_episodes", "total_steps", "next_index"):
        assert getattr(a, attr) == getattr(b, attr), attr
    assert a.bytes_per_step() == b.bytes_per_step()


def test_save_load_round_trip_exact(tmp_path):
    a = Replay(capacity_steps=40, directory=tmp_path, seed=1)
    for i in range(7):
        a.add(state_episode(6 + i, tag=i))
    a.sample(4, 3)  # advance the RNG
    state = a.state_dict()

    b = Replay(capacity_steps=40, directory=tmp_path, seed=123)
    assert b.load() == a.num_episodes
    b.load_state_dict(state)
    _assert_same_contents(a, b)
    assert [int(e["tag"][0]) for e in b.episodes()] == [4, 5, 6]
    sa, sb = a.sample(8, 4), b.sample(8, 4)
    for k in sa:
        np.testing.assert_array_equal(sa[k], sb[k])
    # The resumed run continues with the next index, and loading again duplicates nothing.
    a.add(state_episode(3, tag=7))
    b.add(state_episode(3, tag=7))
    assert b.load() == b.num_episodes
    _assert_same_contents(a, b)
    assert _files(tmp_path)[-1] == "ep-00000007-3.npz" and len(_files(tmp_path)) == 8


def test_round_trip_images(tmp_path):
    a = Replay(capacity_steps=1000, directory=tmp_path)
    for i in range(3):
        a.add(image_episode(12, tag=i))
    b = Replay(capacity_steps=1000, directory=tmp_path)
    assert b.load() == 3
    _assert_same_contents(a, b)
    assert next(b.episodes())["image"].dtype == np.uint8


def test_new_replay_on_old_directory_never_overwrites(tmp_path):
    a = Replay(100, directory=tmp_path)
    a.add(state_episode(4, tag=0))
    b = Replay(100, directory=tmp_path)  # no load: still must not reuse index 0
    b.add(state_episode(5, tag=1))
    assert _files(tmp_path) == ["ep-00000000-4.npz", "ep-00000001-5.npz"]


def test_truncated_file_skipped_and_kept(tmp_path, caplog):
    a = Replay(capacity_steps=1000, directory=tmp_path)
    for i in range(4):
        a.add(state_episode(10, tag=i))
    bad = tmp_path / "ep-00000002-10.npz"
    data = bad.read_bytes()
    bad.write_bytes(data[: len(data) // 2])
    b = Replay(capacity_steps=1000, directory=tmp_path)
    with caplog.at_level(logging.WARNING, logger="peg.replay"):
        assert b.load() == 3
    assert "ep-00000002-10.npz" in caplog.text
    assert [int(e["tag"][0]) for e in b.episodes()] == [0, 1, 3]
    assert (tmp_path / "ep-00000002-10.npz.corrupt").read_bytes() == data[: len(data) // 2]
    assert not bad.exists()
    assert b.next_index == 4 and b.total_episodes == 4 and b.total_steps == 40
    b.add(state_episode(10, tag=4))
    assert (tmp_path / "ep-00000004-10.npz").exists()
    # Loading again does not trip over the .corrupt file.
    c = Replay(capacity_steps=1000, directory=tmp_path)
    assert c.load() == 4 and c.next_index == 5


def test_stray_temp_file_ignored_and_removed(tmp_path):
    a = Replay(capacity_steps=1000, directory=tmp_path)
    a.add(state_episode(5, tag=0))
    stray = tmp_path / "ep-00000001-9.npz.tmp"
    stray.write_bytes(b"half written")
    b = Replay(capacity_steps=1000, directory=tmp_path)
    assert b.load() == 1
    assert not stray.exists()
    assert b.next_index == 1 and b.total_episodes == 1
    b.add(state_episode(9, tag=1))
    assert _files(tmp_path) == ["ep-00000000-5.npz", "ep-00000001-9.npz"]


def test_load_respects_capacity_newest_first(tmp_path):
    a = Replay(capacity_steps=10_000, directory=tmp_path)
    for i in range(6):
        a.add(state_episode(10, tag=i))
    b = Replay(capacity_steps=25, directory=tmp_path)
    assert b.load() == 2
    assert [int(e["tag"][0]) for e in b.episodes()] == [4, 5]
    assert b.total_episodes == 6 and b.total_steps == 60 and b.num_steps == 20


def test_load_rejects_mixed_key_sets(tmp_path):
    a = Replay(1000, directory=tmp_path)
    a.add(state_episode(5))
    other = Replay(1000, directory=tmp_path)
    other.add(image_episode(5))
    b = Replay(1000, directory=tmp_path)
    with pytest.raises(ValueError, match=re.escape("ep-00000000-5.npz")):
        b.load()
    assert b.num_episodes == 0


def test_sampling_speed_40k_episodes():
    r = Replay(capacity_steps=10_000_000)
    rng = np.random.default_rng(0)
    for i in range(40_000):
        n = int(rng.integers(50, 80))
        r.add(
            {
                "state": np.zeros((n + 1, 4), dtype=np.float32),
                "action": np.zeros((n + 1, 2), dtype=np.float32),
                "is_first": np.zeros(n + 1, dtype=bool),
                "goal": np.full(4, i, dtype=np.float32),
            }
        )
    r.sample(45, 50)
    times = []
    for _ in range(20):
        t0 = time.perf_counter()
        out = r.sample(45, 50)
        times.append(time.perf_counter() - t0)
    assert out["state"].shape == (45, 50, 4)
    assert np.median(times) < 0.01

"""`peg bench update`, `peg bench pickers` and `peg bench env` produce the promised JSON."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from peg.goals.registry import picker_names


def _bench(*args: str):
    out = subprocess.run(
        [sys.executable, "-m", "peg.cli", "bench", *args, "--preset", "debug", "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_bench_update_json():
    r = _bench("update", "--repeats", "1")
    for key in (
        "sec_per_update",
        "flops",
        "fp32_flops_per_s",
        "bf16_flops_per_s",
        "precision",
        "achieved_fraction",
    ):
        assert key in r
    assert r["flops"] > 0 and r["sec_per_update"] > 0
    assert r["peak_memory_of"] == "process_rss" and r["peak_memory_mib"] > 100  # torch alone
    rate = r[f"{r['precision']}_flops_per_s"]
    assert abs(r["achieved_fraction"] - r["flops"] / rate / r["sec_per_update"]) < 1e-9


def test_bench_pickers_covers_every_picker_and_novelty_buffer_sizes():
    rows = _bench("pickers", "--repeats", "1")
    assert {r["picker"] for r in rows} == set(picker_names())
    assert sorted(r["buffer"] for r in rows if r["picker"] == "novelty") == [1000, 10000, 100000]
    for r in rows:
        assert r["ms_per_pick"] > 0 and 0 < r["loop_share"] < 1
    peg = next(r for r in rows if r["picker"] == "peg")
    assert peg["cycle"] == 3  # the debug preset searches every 3 episodes


@pytest.mark.parametrize(
    ("env", "observation", "with_frame"),
    [("pointmaze", "state", False), ("pointmaze-pixel", "pixel", False), ("stack3", "state", True)],
)
def test_bench_env_json(env, observation, with_frame):
    r = _bench("env", "--env", env)
    assert r["env"] == env and r["observation"] == observation
    assert r["steps_per_s"] > 0
    assert ("steps_per_s_with_frame" in r) == with_frame
    if with_frame:
        assert r["steps_per_s_with_frame"] > 0

"""scripts/gpu_check.sh, the one prepared GPU command: `--device cpu --smoke` runs every step of
it on the CPU at tiny sizes within its budget and writes the summary the GPU run writes."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tarfile
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ["bash", str(ROOT / "scripts" / "gpu_check.sh")]
BUDGET = 180  # seconds; the smoke run's own default is 110


def _run(*args: str, timeout: float) -> subprocess.CompletedProcess:
    env = {**os.environ, "PEG_PYTHON": sys.executable}
    env.pop("OUT", None)
    return subprocess.run(
        [*SCRIPT, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.slow
def test_smoke_run_does_every_step_within_its_budget(tmp_path):
    """With a budget for a loaded machine: by default (110 s) a part that would not fit is
    skipped, and this test checks that every part runs."""
    out = tmp_path / "out"
    started = time.monotonic()
    r = _run("--device", "cpu", "--smoke", "--budget", str(BUDGET), str(out), timeout=300)
    wall = time.monotonic() - started
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert json.loads(r.stdout[r.stdout.rindex("\n{\n") :]) == summary  # printed last
    assert summary["device"] == "cpu" and summary["smoke"] and summary["failed"] == []
    assert summary["budget_s"] == BUDGET and summary["within_budget"] and wall < BUDGET + 15
    parts = summary["parts"]

    wheels = (ROOT / "wheels" / "gpu").is_dir()
    assert parts["wheels"]["status"] == ("ok" if wheels else "skipped")
    assert parts["nvidia_smi"]["status"] == ("ok" if shutil.which("nvidia-smi") else "skipped")
    assert parts["torch"]["status"] == "ok" and parts["torch"]["peg_device"] == "cpu"
    assert parts["torch"]["float32_matmul_precision"] == "highest"  # TF32 only on CUDA
    assert parts["torch"]["versions"]["torch"]

    tests = parts["tests"]
    assert tests["status"] == "ok" and tests["tests"] == tests["passed"] == 1
    assert "tests/agent/test_optim.py" in tests["files"] and "tests/test_cli.py" in tests["files"]
    assert all(job["status"] == "ok" for job in parts["warm_compile"].values())
    assert len(parts["warm_compile"]) == 1  # the one compile configuration

    bench = parts["bench"]
    assert {(b["precision"], b["compile"]) for b in bench} == {("fp32", False), ("bf16", True)}
    for b in bench:
        assert b["status"] == "ok" and b["sec_per_update"] > 0 and b["flops"] > 0
        assert b["fp32_flops_per_s"] > 0 and b["bf16_flops_per_s"] > 0
    rows = [json.loads(line) for line in (out / "bench.jsonl").read_text().splitlines()]
    assert [r["device"] for r in rows] == ["cpu", "cpu"]
    assert [r["compile"] for r in rows] == [False, True]

    # 400 steps, or stopped by SIGINT at the time limit on a slow machine: checkpointed.
    train = parts["train"]
    assert train["status"] in ("ok", "stopped") and 0 < train["env_steps"] <= 400
    assert train["env_steps_per_s_overall"] > 0
    with tarfile.open(out / "train-run.tar.gz") as tar:
        names = tar.getnames()
    assert "pointmaze-debug/config.yaml" in names and "pointmaze-debug/metrics.jsonl" in names
    episodes = sum(n.startswith("pointmaze-debug/replay/ep-") for n in names)
    assert episodes * 50 == train["env_steps"]
    assert any(n.startswith("pointmaze-debug/checkpoints/ckpt-") for n in names)  # small here
    assert len(summary["out_files"]) <= 8  # what the GPU machine sends back


def test_bad_arguments_are_one_line_and_exit_2(tmp_path):
    r = _run("--device", "tpu", str(tmp_path), timeout=60)
    assert r.returncode == 2 and "tpu" in r.stderr and "cuda" in r.stderr
    r = _run("--smoke", timeout=60)  # no OUT_DIR and no $OUT
    assert r.returncode == 2 and "OUT" in r.stderr

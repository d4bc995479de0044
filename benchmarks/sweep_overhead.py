"""Ray's overhead per trial: the trials of a sweep file run one at a time with plain `peg train`,
then as `peg sweep --num-cpus 1` on a local Ray, then as `peg sweep --address` on a cluster of
this machine (ray.cluster_utils.Cluster: a head without CPUs, one worker node of one CPU).

Run: .venv/bin/python benchmarks/sweep_overhead.py [--spec sweeps/smoke.yaml] [--out JSON]
Prints (and writes to --out) one JSON object: seconds of each plain trial and their sum; per
sweep its wall seconds, the start-up seconds (command start to the first trial's start, read from
logs/NAME.attempts.jsonl) and the overhead per trial ((wall - plain sum) / trials).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from peg.sweep import read_attempts
from peg.sweep_spec import load_spec

PEG = [sys.executable, "-m", "peg.cli"]


def _run(cmd: list[str]) -> float:
    start = time.time()
    # The environment as it is now: the test cluster sets RAY_AUTH_MODE when it starts.
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    done = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if done.returncode != 0:
        sys.exit(f"{' '.join(cmd)} exited with {done.returncode}:\n{done.stdout}{done.stderr}")
    return time.time() - start


def _sweep(spec: Path, sweep_dir: Path, names: list[str], plain: float, *flags: str) -> dict:
    start = time.time()
    wall = _run([*PEG, "sweep", str(spec), "--dir", str(sweep_dir), *flags])
    logs = sweep_dir / "logs"
    starts = [read_attempts(logs / f"{n}.attempts.jsonl")[0]["started"] for n in names]
    return {
        "wall_s": round(wall, 1),
        "startup_s": round(min(starts) - start, 1),
        "overhead_per_trial_s": round((wall - plain) / len(names), 1),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spec", type=Path, default=Path("sweeps/smoke.yaml"))
    parser.add_argument("--out", type=Path, default=None)
    ns = parser.parse_args()
    trials = load_spec(ns.spec).trials()
    names = [t.name for t in trials]
    out: dict = {"spec": str(ns.spec), "trials": len(trials), "load_before": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        out["plain_s"] = {
            t.name: round(_run([*PEG, "train", *t.train_args(root / "plain" / t.name)]), 1)
            for t in trials
        }
        plain = sum(out["plain_s"].values())
        out["plain_sum_s"] = round(plain, 1)
        out["local_ray"] = _sweep(ns.spec, root / "local", names, plain, "--num-cpus", "1")
        from ray.cluster_utils import Cluster

        cluster = Cluster(
            initialize_head=True,
            head_node_args={"num_cpus": 0, "include_dashboard": False},
            enable_token_auth=False,
        )
        try:
            cluster.add_node(num_cpus=1)
            cluster.wait_for_nodes()
            out["cluster"] = _sweep(
                ns.spec, root / "cluster", names, plain, "--address", cluster.address
            )
        finally:
            cluster.shutdown()
    out["load_after"] = os.getloadavg()
    text = json.dumps(out, indent=1)
    print(text)
    if ns.out:
        ns.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

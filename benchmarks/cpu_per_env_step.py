"""CPU seconds per env step of running `peg train` processes, sampled from /proc.

    python benchmarks/cpu_per_env_step.py sample OUT.jsonl RUN [RUN ...] [--every 60]
    python benchmarks/cpu_per_env_step.py summary OUT.jsonl

`sample` appends one line per run and sample: wall time, the trainer's CPU seconds (user +
system, from /proc/PID/stat) and the newest env step in RUN/metrics.jsonl. It runs until no
sampled trainer is alive. `summary` prints, per run and trainer pid, the CPU seconds spent per env
step between the first and the last sample (prefill and pretraining excluded when the first
sample comes after them), which is independent of how loaded the machine was.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from peg.run.rundir import lock_holder

TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of a process, or None when it has exited."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except FileNotFoundError:
        return None
    return (int(fields[11]) + int(fields[12])) / TICKS


def last_step(run: Path) -> int:
    """The newest env step logged in RUN/metrics.jsonl (0 when none)."""
    step = 0
    path = run / "metrics.jsonl"
    if path.exists():
        for line in path.read_bytes().splitlines()[-50:]:
            try:
                step = max(step, int(json.loads(line).get("step", 0)))
            except (ValueError, AttributeError):
                continue
    return step


def sample(out: Path, runs: list[Path], every: float) -> None:
    """Append samples of every run to OUT until none of their trainers is alive."""
    while True:
        alive = 0
        with out.open("a") as f:
            for run in runs:
                pid = lock_holder(run)
                cpu = cpu_seconds(pid) if pid else None
                if cpu is None:
                    continue
                alive += 1
                row = {"run": str(run), "pid": pid, "time": time.time(), "cpu_s": cpu}
                f.write(json.dumps({**row, "step": last_step(run)}) + "\n")
        if not alive:
            return
        time.sleep(every)


def summary(out: Path) -> list[dict]:
    """CPU seconds per env step per (run, pid) between its first and last sample."""
    first: dict[tuple[str, int], dict] = {}
    last: dict[tuple[str, int], dict] = {}
    for line in out.read_text().splitlines():
        row = json.loads(line)
        key = (row["run"], row["pid"])
        first.setdefault(key, row)
        last[key] = row
    rows = []
    for key, a in first.items():
        b = last[key]
        steps, cpu = b["step"] - a["step"], b["cpu_s"] - a["cpu_s"]
        rows.append(
            {
                "run": key[0],
                "pid": key[1],
                "steps": [a["step"], b["step"]],
                "cpu_s": round(cpu, 1),
                "cpu_s_per_env_step": round(cpu / steps, 4) if steps else None,
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("mode", choices=["sample", "summary"])
    parser.add_argument("out", type=Path)
    parser.add_argument("runs", nargs="*", type=Path)
    parser.add_argument("--every", type=float, default=60.0)
    args = parser.parse_args()
    if args.mode == "sample":
        sample(args.out, args.runs, args.every)
    else:
        for row in summary(args.out):
            print(json.dumps(row))


if __name__ == "__main__":
    main()

"""The body of scripts/gpu_check.sh: every CUDA claim of peg measured in one command.

Runs peg from the source tree (PYTHONPATH=src) with this interpreter, after installing the
wheels in wheels/gpu (scripts/gpu_wheels.sh) into a temporary folder. Parts, in order, each with
its own time limit inside one budget (a part that would not fit is skipped with a note):

  wheels  pip install --target of wheels/gpu
  info    nvidia-smi and torch's view of the device
  tests   pytest -m device --device DEVICE (the tests that take the device), while the
          `--compile` bench configurations compile once in the background (warming inductor's
          cache, so the timed compile runs below do not spend their limit compiling)
  bench   peg bench update --json at each preset and precision, eager and --compile
  train   peg train on Point Maze at the training preset for what is left, stopped by SIGINT
          (it checkpoints); its run directory packed as OUT/train-run.tar.gz
  summary OUT/summary.json, also printed last

Uses the standard library only, so a broken torch or peg still gives a summary.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tarfile
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
FILE_LIMIT = 16 * 2**20  # the largest file the GPU machine sends back
FINISH_S = 3  # seconds kept for stopping the last part and writing the summary


class Plan:
    """Sizes and limits (seconds) of one mode: the GPU check or the CPU smoke run."""

    def __init__(self, smoke: bool) -> None:
        self.budget = 110 if smoke else 470
        # (preset, precision, compile) of each bench run: the eager ones first (seconds each),
        # the paper's sizes and bf16 (what a GPU run uses) first within each; the smoke run keeps
        # one of each kind.
        self.bench_configs = (
            [("debug", "fp32", False), ("debug", "bf16", True)]
            if smoke
            else [
                (preset, precision, compile_)
                for compile_ in (False, True)
                for preset in ("paper", "cpu")
                for precision in ("bf16", "fp32")
            ]
        )
        self.train_preset = "debug" if smoke else "paper"
        # The smoke run stops after two episode batches past the debug prefill; the GPU run at
        # its time limit.
        self.train_args = ["--steps", "400"] if smoke else []
        self.bench_args = ["--repeats", "1", "--warmup", "0"] if smoke else ["--repeats", "5"]
        self.compile_warmup = [] if smoke else ["--warmup", "2"]
        self.tests_filter = ["-k", "reads_the_device_once"] if smoke else []
        self.tests_limit = 60 if smoke else 180
        self.eager_limit, self.eager_need = (45, 5) if smoke else (45, 20)
        self.compile_limit, self.compile_need = (45, 5) if smoke else (75, 30)
        # Time to start, train a little and stop cleanly (the grace) after the stop signal.
        self.train_need, self.train_grace = (25, 10) if smoke else (90, 30)
        self.pack_reserve = 5 if smoke else 20


class Check:
    def __init__(self, out: Path, device: str, smoke: bool, budget: float | None) -> None:
        self.out, self.device, self.smoke = out, device, smoke
        self.plan = Plan(smoke)
        if budget is not None:
            self.plan.budget = budget
        self.start = time.monotonic()
        self.deadline = self.start + self.plan.budget
        self.work = Path(tempfile.mkdtemp(prefix="peg-gpu-check-"))
        self.log = open(out / "log.txt", "w")  # noqa: SIM115 (open for the whole run)
        self.children: list[subprocess.Popen] = []
        self.env = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(self.work / "site")]),
            "PYTHONUNBUFFERED": "1",
            "PYTHONWARNINGS": "ignore",
            "MPLBACKEND": "Agg",
            # Shared by the background compiles and the timed runs.
            "TORCHINDUCTOR_CACHE_DIR": str(self.work / "inductor"),
        }
        self.summary: dict[str, Any] = {
            "device": device,
            "smoke": smoke,
            "budget_s": self.plan.budget,
            "python": sys.version.split()[0],
            "parts": {},
        }

    def left(self) -> float:
        """Seconds of the budget left for parts (the summary's few seconds kept)."""
        return self.deadline - FINISH_S - time.monotonic()

    def note(self, text: str) -> None:
        line = f"[gpu_check {time.monotonic() - self.start:6.1f} s] {text}"
        print(line, flush=True)
        self.log.write(line + "\n")
        self.log.flush()

    def run(
        self,
        name: str,
        cmd: list[str],
        limit: float,
        need: float,
        reserve: float = 0.0,
        env: dict[str, str] | None = None,
        stop_signal: int | None = None,
        grace: float = 0.0,
    ) -> dict[str, Any]:
        """Run `cmd` for at most min(`limit`, time left - `reserve`) seconds, or skip it when
        that is under `need`. With `stop_signal`, the process gets it `grace` seconds before
        the limit (a clean stop), and is killed at the limit."""
        avail = self.left() - reserve
        if avail < need:
            note = f"{max(self.left(), 0):.0f} s of the budget left"
            note += f" ({reserve:.0f} s of it kept for later parts)" if reserve else ""
            self.note(f"{name}: skipped: {note}, needs {need:.0f} s")
            return {"status": "skipped", "note": f"{note}, needs {need:.0f} s"}
        timeout = min(limit, avail)
        shown = ["<script>" if "\n" in a else a for a in cmd]
        self.note(f"{name}: {' '.join(shown)} (limit {timeout:.0f} s)")
        started = time.monotonic()
        try:
            proc = subprocess.Popen(
                cmd,
                cwd=ROOT,
                env=env or self.env,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                start_new_session=True,
            )
        except OSError as e:
            self.note(f"{name}: could not start: {e}")
            return {"status": "failed", "note": str(e)}
        self.children.append(proc)
        status = "ok"
        try:
            first = timeout - grace if stop_signal is not None else timeout
            output, _ = proc.communicate(timeout=max(first, 1.0))
        except Stopped:
            _kill(proc)
            raise
        except subprocess.TimeoutExpired:
            if stop_signal is not None:
                proc.send_signal(stop_signal)
                status = "stopped"
                try:
                    output, _ = proc.communicate(timeout=max(grace, 1.0))
                except subprocess.TimeoutExpired:
                    status = "timeout"
            else:
                status = "timeout"
            if status == "timeout":
                _kill(proc)
                output, _ = proc.communicate()
        wall = time.monotonic() - started
        # peg stops by the signal with 0; met before training's handler or while exiting, it
        # ends with 130 (peg's KeyboardInterrupt) or the signal itself: nothing is lost.
        stopped_rc = (0, 130, -stop_signal) if status == "stopped" and stop_signal else (0,)
        if status != "timeout" and proc.returncode not in stopped_rc:
            status = "failed"
        self.log.write(f"===== {name} (rc {proc.returncode}, {wall:.1f} s, {status})\n{output}\n")
        self.log.flush()
        self.note(f"{name}: {status} (rc {proc.returncode}) in {wall:.1f} s")
        return {"status": status, "rc": proc.returncode, "wall_s": round(wall, 1), "output": output}

    # The parts.

    def wheels(self) -> None:
        wheels = sorted(str(p) for p in (ROOT / "wheels" / "gpu").glob("*.whl"))
        if not wheels:
            self.summary["parts"]["wheels"] = {
                "status": "skipped",
                "note": "no wheels/gpu (run scripts/gpu_wheels.sh here and carry wheels/gpu)",
            }
            return
        cmd = [sys.executable, "-m", "pip", "install", "-q", "--no-index", "--no-deps"]
        cmd += ["--no-compile", "--no-cache-dir", "--target", str(self.work / "site"), *wheels]
        r = self.run("wheels", cmd, limit=60, need=5)
        self.summary["parts"]["wheels"] = _brief(r) | {"wheels": [Path(w).name for w in wheels]}

    def info(self) -> None:
        if shutil.which("nvidia-smi") is None:
            self.summary["parts"]["nvidia_smi"] = {"status": "skipped", "note": "no nvidia-smi"}
        else:
            r = self.run("nvidia_smi", ["nvidia-smi"], limit=20, need=2)
            (self.out / "nvidia-smi.txt").write_text(r.get("output", ""))
            query = "name,memory.total,driver_version,clocks.sm,clocks.max.sm,power.limit"
            q = self.run(
                "nvidia_smi_query",
                ["nvidia-smi", f"--query-gpu={query}", "--format=csv,noheader"],
                limit=20,
                need=2,
            )
            self.summary["parts"]["nvidia_smi"] = _brief(r) | {"gpu": q.get("output", "").strip()}
        r = self.run("torch", [sys.executable, "-c", TORCH_INFO, self.device], limit=60, need=5)
        self.summary["parts"]["torch"] = _brief(r) | _last_json(r)

    def start_warm(self) -> list[tuple[str, subprocess.Popen, float]]:
        """The compile configurations, compiled once each in the background."""
        jobs = []
        for preset, precision, compile_ in self.plan.bench_configs:
            if not compile_:
                continue
            cmd = [*self._bench_cmd(preset, precision, True), "--repeats", "1", "--warmup", "1"]
            name = f"warm {preset} {precision}"
            self.note(f"{name}: {' '.join(cmd)} (background)")
            log = open(self.work / f"warm-{preset}-{precision}.log", "w")  # noqa: SIM115
            proc = subprocess.Popen(
                cmd,
                cwd=ROOT,
                env=self._bench_env(True),
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
            self.children.append(proc)
            jobs.append((name, proc, time.monotonic()))
        return jobs

    def end_warm(self, jobs: list[tuple[str, subprocess.Popen, float]], until: float) -> None:
        """Waits for the background compiles until `until`, stops those still compiling."""
        done = {}
        for name, proc, started in jobs:
            try:
                proc.wait(timeout=max(until - time.monotonic(), 0.1))
                status = "ok" if proc.returncode == 0 else f"failed (rc {proc.returncode})"
            except subprocess.TimeoutExpired:
                _kill(proc)
                proc.wait()
                status = "stopped unfinished"
            done[name] = {"status": status, "wall_s": round(time.monotonic() - started, 1)}
            self.note(f"{name}: {status}")
        for path in sorted(self.work.glob("warm-*.log")):
            self.log.write(f"===== {path.stem}\n{path.read_text()}\n")
        self.summary["parts"]["warm_compile"] = done

    def tests(self) -> None:
        files = sorted(
            str(p.relative_to(ROOT))
            for p in (ROOT / "tests").rglob("test_*.py")
            if "mark.device" in p.read_text()
        )
        xml = self.out / "tests.xml"
        cmd = [sys.executable, "-m", "pytest", "-q", "-m", "device", "--device", self.device]
        cmd += ["-p", "no:cacheprovider", "--basetemp", str(self.work / "pytest")]
        cmd += ["--junitxml", str(xml), *self.plan.tests_filter]
        if not self.smoke and importlib.util.find_spec("xdist") is not None:
            cmd += ["-n", "4"]
        started = time.monotonic()
        warm = self.start_warm()
        r = self.run("tests", [*cmd, *files], limit=self.plan.tests_limit, need=20)
        # The compiles may go on after the tests, within the tests' limit and the budget.
        budget_end = time.monotonic() + self.left() - self._after_bench()
        until = min(started + self.plan.tests_limit, budget_end)
        self.end_warm(warm, until=max(time.monotonic(), until))
        self.summary["parts"]["tests"] = _brief(r) | {"files": files} | _junit(xml)

    def bench(self) -> None:
        rows, parts = [], []
        reserve = self._after_bench()
        for preset, precision, compile_ in self.plan.bench_configs:
            limit = self.plan.compile_limit if compile_ else self.plan.eager_limit
            need = self.plan.compile_need if compile_ else self.plan.eager_need
            name = f"bench {preset} {precision} {'compile' if compile_ else 'eager'}"
            cmd = self._bench_cmd(preset, precision, compile_)
            cmd += self.plan.bench_args + (self.plan.compile_warmup if compile_ else [])
            r = self.run(name, cmd, limit, need, reserve, env=self._bench_env(compile_))
            row = {"preset": preset, "precision": precision, "compile": compile_}
            result = _last_json(r)
            rows.append(row | result)
            parts.append(row | _brief(r) | {k: result[k] for k in BENCH_KEYS if k in result})
        with open(self.out / "bench.jsonl", "w") as f:
            f.writelines(json.dumps(row) + "\n" for row in rows)
        self.summary["parts"]["bench"] = parts

    def train(self) -> None:
        logdir = self.work / "train" / f"pointmaze-{self.plan.train_preset}"
        cmd = [sys.executable, "-m", "peg.cli", "train", "--env", "pointmaze"]
        cmd += ["--preset", self.plan.train_preset, "--device", self.device]
        cmd += ["--logdir", str(logdir), "--no-progress", *self.plan.train_args]
        r = self.run(
            "train",
            cmd,
            limit=self.plan.budget,
            need=self.plan.train_need,
            reserve=self.plan.pack_reserve,
            stop_signal=signal.SIGINT,
            grace=self.plan.train_grace,
        )
        part = _brief(r) | {"preset": self.plan.train_preset}
        if "wall_s" in r and logdir.exists():
            part |= _train_speed(logdir, r["wall_s"])
            part |= self._pack(logdir)
        self.summary["parts"]["train"] = part

    def _pack(self, logdir: Path) -> dict[str, Any]:
        """OUT/train-run.tar.gz; checkpoints left out when they alone exceed the file limit."""
        ckpts = sorted(logdir.glob("checkpoints/*"))
        size = sum(p.stat().st_size for p in ckpts)
        left_out = [f"{p.name} ({p.stat().st_size / 2**20:.1f} MiB)" for p in ckpts]
        keep = size < FILE_LIMIT // 2
        archive = self.out / "train-run.tar.gz"
        with tarfile.open(archive, "w:gz") as tar:
            tar.add(
                logdir,
                arcname=logdir.name,
                filter=lambda t: t if keep or "/checkpoints/" not in t.name + "/" else None,
            )
        info: dict[str, Any] = {"archive_mib": round(archive.stat().st_size / 2**20, 2)}
        if not keep:
            info["checkpoints_left_out"] = left_out
        if archive.stat().st_size > FILE_LIMIT:
            info["note"] = "archive over 16 MiB: it does not come back from the GPU machine"
        return info

    # Helpers.

    def _after_bench(self) -> float:
        """Seconds kept for the training and packing."""
        return self.plan.train_need + self.plan.pack_reserve

    def _bench_cmd(self, preset: str, precision: str, compile_: bool) -> list[str]:
        cmd = [sys.executable, "-m", "peg.cli", "bench", "update", "--json", "--env", "pointmaze"]
        cmd += ["--preset", preset, "--precision", precision, "--device", self.device]
        return cmd + (["--compile"] if compile_ else [])

    def _bench_env(self, compile_: bool) -> dict[str, str]:
        # On CPU inductor compiles for minutes; the smoke run checks the plumbing only.
        if compile_ and self.smoke:
            return self.env | {"TORCH_COMPILE_DISABLE": "1"}
        return self.env

    def finish(self) -> int:
        for proc in self.children:
            _kill(proc)
        parts = self.summary["parts"]
        failed = sorted(
            name
            for name, part in parts.items()
            if isinstance(part, dict) and part.get("status") in ("failed", "timeout")
        )
        failed += [
            f"bench {p['preset']} {p['precision']} {'compile' if p['compile'] else 'eager'}"
            for p in parts.get("bench", [])
            if p.get("status") in ("failed", "timeout")
        ]
        wall = time.monotonic() - self.start
        self.summary |= {
            "wall_s": round(wall, 1),
            "within_budget": wall <= self.plan.budget,
            "failed": failed,
            "out_files": sorted({*(p.name for p in self.out.iterdir()), "summary.json"}),
        }
        text = json.dumps(self.summary, indent=1)
        (self.out / "summary.json").write_text(text + "\n")
        self.log.close()
        shutil.rmtree(self.work, ignore_errors=True)
        print(text, flush=True)
        return 1 if failed else 0


BENCH_KEYS = (
    "sec_per_update",
    "achieved_fraction",
    "flops",
    "fp32_flops_per_s",
    "bf16_flops_per_s",
    "peak_memory_mib",
)

# torch's view of the device, as one JSON line; argv[1] is the device peg is asked for.
TORCH_INFO = r"""
import importlib.metadata as md, json, sys
out = {}
for name in ("torch", "numpy", "gymnasium", "tyro", "pyyaml", "rich", "tensorboard", "scipy",
             "scikit-learn", "matplotlib", "imageio", "pytest", "pytest-timeout", "hypothesis",
             "pytest-xdist", "triton"):
    try:
        out[name] = md.version(name)
    except md.PackageNotFoundError:
        out[name] = None
out = {"versions": out}
import torch
out["cuda_available"] = torch.cuda.is_available()
out["torch_cuda"] = torch.version.cuda
if torch.cuda.is_available():
    p = torch.cuda.get_device_properties(0)
    out |= {"name": p.name, "capability": list(torch.cuda.get_device_capability(0)),
            "memory_gib": round(p.total_memory / 2**30, 1),
            "multiprocessors": p.multi_processor_count,
            "bf16_supported": torch.cuda.is_bf16_supported()}
from peg.device import pick_device, resolve_precision
device = pick_device(sys.argv[1])
out |= {"peg_device": str(device), "peg_auto_precision": resolve_precision("auto", device)}
out["float32_matmul_precision"] = torch.get_float32_matmul_precision()  # "high": TF32
print(json.dumps(out))
"""


class Stopped(Exception):
    """SIGTERM or SIGINT reached this script: it stops its parts and writes the summary."""


def _stop(signum: int, _frame: Any) -> None:
    raise Stopped(f"stopped by {signal.Signals(signum).name}")


def _kill(proc: subprocess.Popen) -> None:
    """SIGKILL to a child's process group (each child runs in a session of its own)."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)


def _brief(r: dict[str, Any]) -> dict[str, Any]:
    """A part's result without its output (in log.txt), with the output's last line if the
    part did not succeed."""
    brief = {k: v for k, v in r.items() if k != "output"}
    if r.get("status") in ("failed", "timeout") and r.get("output", "").strip():
        brief["last_line"] = r["output"].strip().splitlines()[-1][-300:]
    return brief


def _last_json(r: dict[str, Any]) -> dict[str, Any]:
    for line in reversed(r.get("output", "").strip().splitlines()):
        if line.startswith("{"):
            try:
                return json.loads(line)
            except json.JSONDecodeError:
                return {}
    return {}


def _junit(path: Path) -> dict[str, Any]:
    if not path.exists():
        return {}
    root = ET.parse(path).getroot()
    suite = root if root.tag == "testsuite" else root.find("testsuite")
    if suite is None:
        return {}
    counts = {k: int(suite.get(k, 0)) for k in ("tests", "failures", "errors", "skipped")}
    bad = [
        f"{case.get('classname')}::{case.get('name')}"
        for case in suite.iter("testcase")
        if case.find("failure") is not None or case.find("error") is not None
    ]
    passed = counts["tests"] - counts["failures"] - counts["errors"] - counts["skipped"]
    return counts | {"passed": passed, "not_passed": bad}


def _train_speed(logdir: Path, wall: float) -> dict[str, Any]:
    """Env steps on disk, overall per second of the part, and per second of training after
    prefill (first to last training episode file)."""
    episodes = []
    for p in (logdir / "replay").glob("ep-*.npz"):
        m = re.match(r"^ep-(\d+)-(\d+)\.npz$", p.name)
        if m:
            episodes.append((int(m[1]), int(m[2]), p.stat().st_mtime))
    episodes.sort()
    steps = sum(length for _, length, _ in episodes)
    out: dict[str, Any] = {"env_steps": steps, "env_steps_per_s_overall": steps / max(wall, 1e-9)}
    config = (logdir / "config.yaml").read_text() if (logdir / "config.yaml").exists() else ""
    m = re.search(r"^prefill: (\d+)$", config, re.M)
    prefill, total = int(m[1]) if m else 0, 0
    training = []
    for _, length, mtime in episodes:
        total += length
        if total - length >= prefill:  # started after the prefill's steps
            training.append((length, mtime))
    if len(training) >= 2:
        seconds = training[-1][1] - training[0][1]
        out["env_steps_per_s_training"] = sum(n for n, _ in training[1:]) / max(seconds, 1e-9)
        out["training_episodes_timed"] = len(training) - 1
    return out


def main() -> int:
    parser = argparse.ArgumentParser(
        prog="scripts/gpu_check.sh", description=__doc__.split("\n")[0]
    )
    parser.add_argument("out", nargs="?", default=os.environ.get("OUT"), help="default: $OUT")
    parser.add_argument("--device", choices=("cuda", "cpu"), default="cuda")
    parser.add_argument("--smoke", action="store_true", help="tiny sizes, under two minutes")
    parser.add_argument("--budget", type=float, default=None, help="seconds (default 470; 110)")
    ns = parser.parse_args()
    if not ns.out:
        parser.error("no OUT_DIR given and $OUT is not set")
    out = Path(ns.out)
    out.mkdir(parents=True, exist_ok=True)
    check = Check(out, ns.device, ns.smoke, ns.budget)
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, _stop)
    for name, part in (
        ("wheels", check.wheels),
        ("info", check.info),
        ("tests", check.tests),
        ("bench", check.bench),
        ("train", check.train),
    ):
        try:
            part()
        except Stopped as e:
            check.note(f"{name}: {e}; no further part runs")
            check.summary["parts"][f"{name}_error"] = {"status": "failed", "note": str(e)}
            break
        except Exception as e:  # a bug here must still leave the summary
            check.note(f"{name}: {e!r}")
            check.summary["parts"][f"{name}_error"] = {"status": "failed", "note": repr(e)}
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return check.finish()


if __name__ == "__main__":
    sys.exit(main())

"""Where one update's memory goes: the bytes each part saves for its backward pass.

    python benchmarks/update_memory.py [--xs | peg bench update flags ...] [--top 8]

Builds the agent and a synthetic batch as `peg bench update` does (`--xs`: the sheeprl XS flags
of benchmarks/peg_xs_update.py), warms up once, then runs one `Agent.train_step` with an autograd
saved-tensor hook that records every tensor kept for a backward pass. Each storage is counted
once while it lives, in the part that saved it first (world-model loss, achiever objective,
ensemble update, explorer objective). The largest saved tensors of each part are listed with
the operator that saved them. Also prints the process's peak RSS (ru_maxrss) after that update.

Saved tensors are what an autograd graph holds between its forward and backward passes, which
is what dominates the peak at large batch sizes; temporaries freed within the forward pass are
not counted there. A second update runs under the PyTorch profiler with its allocator records
(every allocation and free, with its address and the running total) and reports the peak of
allocated bytes, per part and for the whole update, with the largest allocations alive at that
moment and the operator that made each: what an allocator that returns freed memory at once
would need on top of the parameters, optimiser states and batch. The process's RSS is higher:
glibc keeps freed memory for reuse.

The allocator records replace a Python dispatch mode that followed every tensor with a
weakref: the Python objects that mode gave every tensor kept the autograd engine from adding
gradients in place (a tensor it does not own alone is copied instead), so it reported
out-of-place sums that the uninstrumented update does not make.
"""

from __future__ import annotations

import argparse
import json
import resource
import tempfile
import weakref
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import torch
from peg_xs_update import XS_FLAGS  # this folder is on sys.path when run as a script
from torch.profiler import ProfilerActivity, profile, record_function

from peg.agent import Agent, obs_spec
from peg.bench import synthetic_batch
from peg.cli import parse_train_config
from peg.device import pick_device, resolve_precision
from peg.envs.registry import make_env


class SavedBytes:
    """Counts unique storages saved for backward, by part and by (operator, shape, dtype).

    A storage counts once while any tensor saved on it is alive; an address that the allocator
    hands out again after the first storage was freed counts anew."""

    def __init__(self) -> None:
        self.part = "other"
        self.live: dict[int, list[weakref.ref]] = {}
        self.by_part: dict[str, int] = defaultdict(int)
        self.by_kind: dict[str, dict[tuple[str, str], int]] = defaultdict(lambda: defaultdict(int))

    def pack(self, t: torch.Tensor) -> torch.Tensor:
        storage = t.untyped_storage()
        key = storage.data_ptr()
        refs = [r for r in self.live.get(key, []) if r() is not None]
        if not refs and storage.nbytes() > 0:
            self.by_part[self.part] += storage.nbytes()
            op = type(t.grad_fn).__name__ if t.grad_fn is not None else "leaf/input"
            self.by_kind[self.part][(op, f"{tuple(t.shape)} {t.dtype}")] += storage.nbytes()
        self.live[key] = [*refs, weakref.ref(t)]
        return t

    def region(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def run(*args: Any, **kwargs: Any) -> Any:
            outer, self.part = self.part, name
            try:
                with record_function(name):
                    return fn(*args, **kwargs)
            finally:
                self.part = outer

        return run


def allocator_peak(run: Callable[[], Any], part_names: list[str], top: int) -> dict[str, Any]:
    """Runs `run()` under the profiler's allocator records. Returns the peak of allocated bytes
    above the start, per part (the part whose `record_function` range holds the moment; "other"
    outside them) and overall, with the `top` largest allocations alive at the overall peak as
    (bytes, operator and shape)."""
    with profile(activities=[ProfilerActivity.CPU], profile_memory=True, record_shapes=True) as p:
        run()
    with tempfile.TemporaryDirectory() as tmp:
        p.export_chrome_trace(f"{tmp}/trace.json")
        with open(f"{tmp}/trace.json") as f:
            events = json.load(f)["traceEvents"]
    ranges = [
        (e["ts"], e["ts"] + e["dur"], e["name"]) for e in events if e.get("name") in part_names
    ]
    ops = [e for e in events if e.get("ph") == "X" and e.get("name", "").startswith("aten::")]
    memory = sorted(
        (e for e in events if e.get("name") == "[memory]" and e["args"].get("Device Type") == 0),
        key=lambda e: e["ts"],
    )
    # Innermost operator open at each allocation: a sweep over operator starts and ends.
    marks = sorted(
        [(e["ts"], 1, i) for i, e in enumerate(ops)]
        + [(e["ts"] + e["dur"], 0, i) for i, e in enumerate(ops)]
    )
    alive: dict[int, tuple[int, str]] = {}
    start_total = memory[0]["args"]["Total Allocated"] - memory[0]["args"]["Bytes"]
    peak, at_peak = 0, []
    by_part: dict[str, int] = defaultdict(int)
    open_ops: list[int] = []
    m = 0
    for ev in memory:
        while m < len(marks) and marks[m][0] <= ev["ts"]:
            _, opening, i = marks[m]
            if opening:
                open_ops.append(i)
            elif i in open_ops:
                open_ops.remove(i)
            m += 1
        args = ev["args"]
        if args["Bytes"] > 0:
            op = ops[open_ops[-1]] if open_ops else None
            what = "(no operator)"
            if op is not None:
                dims = op["args"].get("Input Dims", [[]])
                what = f"{op['name'][6:]:28s} inputs {dims[0] if dims else []}"
            alive[args["Addr"]] = (args["Bytes"], what)
        else:
            alive.pop(args["Addr"], None)
        now = args["Total Allocated"] - start_total
        part = next((name for lo, hi, name in ranges if lo <= ev["ts"] <= hi), "other")
        by_part[part] = max(by_part[part], now)
        if now > peak:
            peak, at_peak = now, list(alive.values())
    return {"peak": peak, "by_part": dict(by_part), "largest": sorted(at_peak, reverse=True)[:top]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--xs", action="store_true", help="sheeprl's XS sizes (see above)")
    parser.add_argument("--top", type=int, default=8, help="largest saved tensors per part")
    ns, rest = parser.parse_known_args()
    cfg = parse_train_config([*(XS_FLAGS.split() if ns.xs else []), *rest])
    device = pick_device(cfg.device)
    env = make_env(cfg.env)
    torch.manual_seed(0)
    agent = Agent(obs_spec(env), cfg, device, resolve_precision(cfg.precision, device))
    batch = synthetic_batch(cfg, env, device)
    agent.train_step(batch)  # warm-up: optimiser states exist before counting

    counter = SavedBytes()
    parts = {
        "world model loss": (agent.wm, "loss"),
        "achiever objective": (agent.achiever, "objective"),
        "ensemble update": (agent.explorer.disagreement, "update"),
        "explorer objective": (agent.explorer, "objective"),
    }
    for name, (owner, attr) in parts.items():
        setattr(owner, attr, counter.region(name, getattr(owner, attr)))
    with torch.autograd.graph.saved_tensors_hooks(counter.pack, lambda t: t):
        agent.train_step(batch)
    peak_rss_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # before the profiler
    live = allocator_peak(lambda: agent.train_step(batch), list(parts), ns.top)
    mib = 2**20
    print(
        json.dumps(
            {
                "env": cfg.env,
                "batch": [cfg.batch, cfg.seq_len],
                "precision": agent.precision,
                "saved_mib": {k: round(v / mib, 1) for k, v in counter.by_part.items()},
                "live_peak_mib": {k: round(v / mib, 1) for k, v in live["by_part"].items()},
                "live_peak_update_mib": round(live["peak"] / mib, 1),
                "peak_rss_mib": round(peak_rss_mib),
            }
        )
    )
    print(f"\nalive at the update's peak ({live['peak'] / mib:.1f} MiB), the largest:")
    for size, what in live["largest"]:
        print(f"  {size / mib:9.1f} MiB  {what}")
    for part, kinds in counter.by_kind.items():
        print(f"\n{part}: {counter.by_part[part] / mib:.1f} MiB saved")
        for (op, shape), size in sorted(kinds.items(), key=lambda kv: -kv[1])[: ns.top]:
            print(f"  {size / mib:9.1f} MiB  {op:28s} {shape}")


if __name__ == "__main__":
    main()

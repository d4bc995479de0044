"""Where one update's memory goes: the bytes each part saves for its backward pass.

    python benchmarks/update_memory.py [--xs | peg bench update flags ...] [--top 8]

Builds the agent and a synthetic batch as `peg bench update` does (`--xs`: the sheeprl XS flags
of benchmarks/peg_xs_update.py), warms up once, then runs one `Agent.train_step` with an autograd
saved-tensor hook that records every tensor kept for a backward pass. Each storage is counted
once while it lives, in the part that saved it first (world-model loss, achiever objective,
ensemble update, explorer objective). The largest saved tensors of each part are listed with
the operator that saved them. Also prints the process's peak RSS (ru_maxrss) after the update.

Saved tensors are what an autograd graph holds between its forward and backward passes, which
is what dominates the peak at large batch sizes; temporaries freed within the forward pass are
not counted there. The same run also tracks every tensor the update creates (a dispatch mode)
and reports the peak of those alive at once, per part and for the whole update, with the
largest storages alive at that moment and the operator that made each: what an allocator that
returns freed memory at once would need on top of the parameters, optimiser states and batch.
The process's RSS is higher: glibc keeps freed memory for reuse.
"""

from __future__ import annotations

import argparse
import json
import resource
import weakref
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import torch
from peg_xs_update import XS_FLAGS  # this folder is on sys.path when run as a script
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_flatten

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
                return fn(*args, **kwargs)
            finally:
                self.part = outer

        return run


class LiveBytes(TorchDispatchMode):
    """Bytes of the storages that operators created and that are still referenced, with the
    peak per part (the part named by `parts.part` when the peak was reached).

    A storage counts while any tensor created on it is alive. Run it under saved-tensor hooks
    that return the tensor itself (SavedBytes.pack): a graph then keeps the tensor objects
    that it saved alive, so their storages stay counted until the graph is freed."""

    def __init__(self, parts: SavedBytes) -> None:
        super().__init__()
        self.parts = parts
        self.refs: dict[int, int] = defaultdict(int)
        self.size: dict[int, int] = {}
        self.made_by: dict[int, str] = {}
        self.now = 0
        self.peak = 0
        self.peak_by_part: dict[str, int] = defaultdict(int)
        self.at_peak: list[tuple[int, str]] = []  # (bytes, what) of the live storages

    def largest_at_peak(self, top: int) -> list[tuple[int, str]]:
        """The `top` largest storages alive when the update's peak was reached."""
        return sorted(self.at_peak, reverse=True)[:top]

    def _release(self, key: int) -> None:
        self.refs[key] -= 1
        if self.refs[key] == 0:
            self.now -= self.size.pop(key)
            del self.refs[key], self.made_by[key]

    def __torch_dispatch__(
        self, func: Any, types: Any, args: tuple = (), kwargs: dict | None = None
    ) -> Any:
        out = func(*args, **(kwargs or {}))
        for t in tree_flatten(out)[0]:
            if not isinstance(t, torch.Tensor):
                continue
            storage = t.untyped_storage()
            key = storage.data_ptr()
            if key == 0:
                continue
            if key not in self.size:
                self.size[key] = storage.nbytes()
                self.made_by[key] = f"{func.__name__:28s} {tuple(t.shape)} {t.dtype}"
                self.now += self.size[key]
            self.refs[key] += 1
            weakref.finalize(t, self._release, key)
        part = self.parts.part
        self.peak_by_part[part] = max(self.peak_by_part[part], self.now)
        if self.now > self.peak:
            self.peak = self.now
            self.at_peak = [(self.size[k], self.made_by[k]) for k in self.size]
        return out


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
    live = LiveBytes(counter)
    with torch.autograd.graph.saved_tensors_hooks(counter.pack, lambda t: t), live:
        agent.train_step(batch)
    mib = 2**20
    print(
        json.dumps(
            {
                "env": cfg.env,
                "batch": [cfg.batch, cfg.seq_len],
                "precision": agent.precision,
                "saved_mib": {k: round(v / mib, 1) for k, v in counter.by_part.items()},
                "live_peak_mib": {k: round(v / mib, 1) for k, v in live.peak_by_part.items()},
                "live_peak_update_mib": round(max(live.peak_by_part.values()) / mib, 1),
                "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
            }
        )
    )
    print(f"\nalive at the update's peak ({live.peak / mib:.1f} MiB), the largest:")
    for size, what in live.largest_at_peak(ns.top):
        print(f"  {size / mib:9.1f} MiB  {what}")
    for part, kinds in counter.by_kind.items():
        print(f"\n{part}: {counter.by_part[part] / mib:.1f} MiB saved")
        for (op, shape), size in sorted(kinds.items(), key=lambda kv: -kv[1])[: ns.top]:
            print(f"  {size / mib:9.1f} MiB  {op:28s} {shape}")


if __name__ == "__main__":
    main()

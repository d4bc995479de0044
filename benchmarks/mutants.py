"""Mutation check of the test suite: small deliberate bugs, one at a time, each in a copy of the
working tree, and the tests that should catch them (docs/reliability.md, "Mutation check").

A mutant is caught when its tests fail (pytest exit 1); missed when they pass; an error when
pytest could not run them (exit 2-5, e.g. a mutation that no longer imports). First the union
of the named tests runs once on the unmutated copy: a caught mutant means something only if
those tests pass without it.

Run: bash scripts/mutants.sh [--only NAME ...] [--no-baseline] [--list]
(`.venv/bin/python benchmarks/mutants.py` with the same arguments). tests/test_mutants.py checks
that every mutation still applies to the current source.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Mutant:
    """Replace the one occurrence of `old` in `path` by `new`; `tests` should then fail."""

    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]

    def apply(self, text: str) -> str:
        count = text.count(self.old)
        if count != 1:
            raise ValueError(f"mutant {self.name}: {self.path} holds its target {count} times")
        return text.replace(self.old, self.new)


KILL = "tests/faults/test_kill_resume.py::test_sigkill_at_random_moments_loses_nothing"
MUTANTS = [
    # The six of issue 29, which the suite let through before it.
    Mutant(
        "picker-never-searches-again",
        "src/peg/goals/planner.py",
        "if self.mean is None or self.picks % self.planner.research_every == 0:",
        "if self.mean is None:",
        ("tests/goals/test_planner.py",),
    ),
    Mutant(
        "goal-distance-not-in-env-steps",
        "src/peg/agent.py",
        "return self.achiever.distance.steps(embed, goal_embed)",
        "return self.achiever.distance(embed, goal_embed)",
        ("tests/run/test_driver.py",),
    ),
    Mutant(
        "episode-written-in-place",
        "src/peg/replay.py",
        "tmp = final.with_name(final.name + _TMP_SUFFIX)",
        "tmp = final",
        ("tests/test_replay.py",),
    ),
    Mutant(
        "resume-reuses-episode-indices",  # counters back to the checkpoint's: no RNG re-derivation
        "src/peg/replay.py",
        '        self._total_episodes = max(self._total_episodes, int(state["total_episodes"]))\n'
        '        self._total_steps = max(self._total_steps, int(state["total_steps"]))\n'
        '        self._next_index = max(self._next_index, int(state["next_index"]))',
        '        self._total_episodes = int(state["total_episodes"])\n'
        '        self._total_steps = int(state["total_steps"])\n'
        '        self._next_index = int(state["next_index"])',
        (KILL,),
    ),
    Mutant(
        "eval-precision-traceback",  # fp64 ends in a KeyError traceback, exit 1
        "src/peg/cli.py",
        '        choices=("auto", "fp32", "bf16"),\n        default=None,\n'
        '        help="act at this precision instead of the run\'s",',
        '        type=lambda p: {"auto": p, "fp32": p, "bf16": p}[p],\n        default=None,\n'
        '        help="act at this precision instead of the run\'s",',
        ("tests/test_cli.py::test_eval_precision_override",),
    ),
    Mutant(
        "envs-lists-two",
        "src/peg/envs/registry.py",
        "        for info in ENV_SPECS.values()\n    ]",
        "        for info in list(ENV_SPECS.values())[:2]\n    ]",
        ("tests/test_cli.py::test_envs_lists_every_environment",),
    ),
    # Mutants the suite caught before issue 29 (a sample, the cheap ones).
    Mutant(
        "goal-shape-unchecked",
        "src/peg/envs/base.py",
        "if array.shape != shape or not np.isfinite(array).all():",
        "if not np.isfinite(array).all():",
        ("tests/envs/test_pointmaze.py::test_reset_goals",),
    ),
    Mutant(
        "resume-without-rng-rederivation",
        "src/peg/run/trainer.py",
        "            self.rng = np.random.default_rng(seq)\n",
        "",
        (
            "tests/faults/test_kill_resume.py::test_resume_shows_the_picker_the_episodes_after_the_checkpoint",
        ),
    ),
    Mutant(
        "hand-over-one-step-early",
        "src/peg/run/driver.py",
        "done = (t > hand_over.goal_steps) | (dist < hand_over.threshold)",
        "done = (t >= hand_over.goal_steps) | (dist < hand_over.threshold)",
        ("tests/run/test_driver.py",),
    ),
    Mutant(
        "cem-refits-to-the-worst",
        "src/peg/goals/planner.py",
        "elites = cand[np.argsort(score)[-max(1, int(cfg.elite_fraction * cfg.samples)) :]]",
        "elites = cand[np.argsort(score)[: max(1, int(cfg.elite_fraction * cfg.samples))]]",
        ("tests/goals/test_planner.py",),
    ),
]


def tree_files(root: Path) -> list[str]:
    """The working tree's files that git tracks or would track (no ignored build outputs)."""
    out = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
        cwd=root,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return [p for p in out.split("\0") if p and (root / p).is_file()]


def copy_tree(root: Path, target: Path) -> None:
    for rel in tree_files(root):
        dest = target / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / rel, dest)


def pytest(copy: Path, tests: list[str]) -> tuple[int, float, str]:
    """Run `tests` in `copy` with its own src first on the path; (exit code, seconds, output)."""
    env = {
        **os.environ,
        "PYTHONPATH": str(copy / "src"),
        "PYTHONDONTWRITEBYTECODE": "1",  # a mutant never runs from a stale .pyc
    }
    start = time.time()
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
        cwd=copy,
        env=env,
        capture_output=True,
        text=True,
    )
    return out.returncode, time.time() - start, out.stdout + out.stderr


def last_line(output: str) -> str:
    lines = [ln for ln in output.splitlines() if ln.strip()]
    return lines[-1] if lines else "no output"


def check_copy_is_imported(copy: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(copy / "src")}
    got = subprocess.run(
        [sys.executable, "-c", "import peg; print(peg.__file__)"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    if not Path(got).is_relative_to(copy):
        raise SystemExit(f"the copy's peg is not the one imported ({got}); cannot run mutants")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", nargs="+", default=None, help="run these mutants only")
    parser.add_argument("--no-baseline", action="store_true", help="skip the unmutated run")
    parser.add_argument("--list", action="store_true", help="list the mutants and exit")
    ns = parser.parse_args()
    names = [m.name for m in MUTANTS]
    if ns.list:
        print("\n".join(names))
        return 0
    unknown = sorted(set(ns.only or ()) - set(names))
    if unknown:
        parser.error(f"unknown mutants {unknown}; valid choices: {', '.join(names)}")
    chosen = [m for m in MUTANTS if ns.only is None or m.name in ns.only]
    with tempfile.TemporaryDirectory(prefix="peg-mutants-") as tmp:
        copy = Path(tmp) / "tree"
        copy_tree(ROOT, copy)
        check_copy_is_imported(copy)
        if not ns.no_baseline:
            union = list(dict.fromkeys(t for m in chosen for t in m.tests))
            rc, seconds, output = pytest(copy, union)
            print(
                f"baseline (no mutant): exit {rc}, {seconds:.0f} s: {last_line(output)}", flush=True
            )
            if rc != 0:
                print(output[-4000:])
                return 1
        print("\n| mutant | tests run | result | s |\n|---|---|---|---:|")
        missed = 0
        for m in chosen:
            path = copy / m.path
            original = path.read_text()
            path.write_text(m.apply(original))
            try:
                rc, seconds, output = pytest(copy, list(m.tests))
            finally:
                path.write_text(original)
            result = {0: "missed", 1: "caught"}.get(rc, f"error (exit {rc}: {last_line(output)})")
            missed += rc != 1
            tests = ", ".join(f"`{t}`" for t in m.tests)
            print(f"| {m.name} | {tests} | {result} | {seconds:.0f} |", flush=True)
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())

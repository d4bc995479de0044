"""The mutation list of benchmarks/mutants.py still applies to the current source: each
mutant's target text occurs exactly once and its tests exist (so the check cannot rot)."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("mutants", ROOT / "benchmarks" / "mutants.py")
mutants = sys.modules.setdefault("mutants", importlib.util.module_from_spec(spec))
spec.loader.exec_module(mutants)


@pytest.mark.parametrize("mutant", mutants.MUTANTS, ids=lambda m: m.name)
def test_mutant_applies_and_names_real_tests(mutant):
    source = (ROOT / mutant.path).read_text()
    mutated = mutant.apply(source)  # raises unless the target occurs exactly once
    assert mutated != source
    compile(mutated, mutant.path, "exec")  # a mutant is a bug, not a syntax error
    for test in mutant.tests:
        path, _, name = test.partition("::")
        assert (ROOT / path).is_file(), test
        if name:
            assert re.search(rf"^def {re.escape(name)}\(", (ROOT / path).read_text(), re.M), test


def test_names_are_unique():
    names = [m.name for m in mutants.MUTANTS]
    assert len(names) == len(set(names))

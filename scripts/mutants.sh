#!/usr/bin/env bash
# Mutation check of the test suite (benchmarks/mutants.py): each listed mutant applied alone to a
# copy of the working tree, then the tests that should catch it. Not part of scripts/test.sh.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
exec .venv/bin/python benchmarks/mutants.py "$@"

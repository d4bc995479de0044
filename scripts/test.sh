#!/usr/bin/env bash
# The whole test suite: lint, format check, pytest. Bootstraps .venv with every extra the tests need.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/bootstrap.sh "dev,mujoco,mario"
.venv/bin/ruff check src tests benchmarks
.venv/bin/ruff format --check src tests benchmarks
# pytest exits 5 when it collects no test; that must fail, so no special case is made for it.
exec .venv/bin/python -m pytest "$@"

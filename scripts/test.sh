#!/usr/bin/env bash
# The whole test suite: lint, format check, pytest. Bootstraps .venv with every extra the tests need.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/bootstrap.sh "dev,mujoco,mario,sweep,robotics"
# tests/test_report.py opens the report in Debian's headless Chromium (driven by playwright with
# executable_path; playwright never downloads a browser here).
if ! command -v chromium >/dev/null 2>&1; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo -n"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null
fi
.venv/bin/ruff check src tests benchmarks
.venv/bin/ruff format --check src tests benchmarks
# pytest exits 5 when it collects no test; that must fail, so no special case is made for it.
exec .venv/bin/python -m pytest "$@"

#!/usr/bin/env bash
# The main job: vector PEG on Point Maze (cpu preset) unless arguments say otherwise. Resumable.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/bootstrap.sh" ""
exec "$ROOT/.venv/bin/peg" train "$@"

#!/usr/bin/env bash
# Creates .venv (Python 3.11) and installs peg with the given extras. Sourced by train.sh and test.sh.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
EXTRAS="${1:-}"
PY="${PEG_PYTHON:-$(command -v python3.11 || true)}"
if [ -z "$PY" ]; then echo "peg needs Python 3.11 (python3.11 not found; set PEG_PYTHON)" >&2; exit 2; fi
if [ ! -x "$VENV/bin/python" ]; then "$PY" -m venv "$VENV"; fi
stamp="$VENV/.peg-installed-$(echo "$EXTRAS" | tr ',' '-')"
if [ ! -f "$stamp" ] || [ "$ROOT/pyproject.toml" -nt "$stamp" ]; then
  # The CPU build of torch 2.13.0 is on this machine's disk; an unpinned torch would pull a CUDA build.
  "$VENV/bin/python" -c "import torch" 2>/dev/null || "$VENV/bin/pip" install -q "torch==2.13.0"
  spec="$ROOT"; [ -n "$EXTRAS" ] && spec="$ROOT[$EXTRAS]"
  "$VENV/bin/pip" install -q -e "$spec"
  touch "$stamp"
fi

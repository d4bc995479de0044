#!/usr/bin/env bash
# One prepared GPU check of peg's CUDA paths, in at most 8 minutes of wall clock:
#   bash scripts/gpu_check.sh [--device cuda|cpu] [--smoke] [--budget S] [OUT_DIR]   (OUT_DIR: $OUT)
# Runs peg from this source tree with the machine's own Python and torch (no venv, no install):
# nvidia-smi and torch's view of the device, the tests marked `device` with --device, peg bench
# update at cpu and paper (fp32, bf16, eager, --compile), then Point Maze training at the paper
# preset for the minutes left, packed as OUT_DIR/train-run.tar.gz; OUT_DIR/summary.json is
# printed last. What the GPU image lacks comes from wheels/gpu (bash scripts/gpu_wheels.sh here;
# carry wheels/gpu). `--device cpu --smoke`: every step on CPU at tiny sizes in under two
# minutes (tests/test_gpu_check.py). PEG_PYTHON picks the interpreter (default python3).
# The steps and their limits: scripts/gpu_check.py.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
exec "${PEG_PYTHON:-python3}" "$ROOT/scripts/gpu_check.py" "$@"

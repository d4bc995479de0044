#!/usr/bin/env bash
# Measures Point Maze runs at their latest checkpoint for a side-by-side comparison (the issue-24
# preset study) and keeps what the result needs under OUT_DIR:
#   benchmarks/preset_study.sh OUT_DIR RANDOM_STEPS NAME=RUN_DIR [NAME=RUN_DIR ...]
# Per run, in OUT_DIR/NAME/: config.yaml and metrics.jsonl (copies), eval_5_episodes.json (`peg eval
# --episodes 5`), rings.jsonl (the achiever's reach by maze distance), explorer.jsonl (imagined
# reward per action rule), distance.jsonl (D by gap). Then coverage.json/png of every run against
# RANDOM_STEPS of uniformly random actions. Reads the run directories only; one thread each.
# PYTHON (default .venv/bin/python) runs it, so PYTHONPATH can point at a frozen worktree's src.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="${PYTHON:-$ROOT/.venv/bin/python}"
OUT="$1"; RANDOM_STEPS="$2"; shift 2
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
mkdir -p "$OUT"
for pair in "$@"; do
  name="${pair%%=*}"; run="${pair#*=}"; dest="$OUT/$name"
  mkdir -p "$dest"
  cp "$run/config.yaml" "$run/metrics.jsonl" "$dest/"
  "$PY" -m peg.cli eval --logdir "$run" --episodes 5 >"$dest/eval_5_episodes.json"
  "$PY" "$ROOT/benchmarks/eval_distances.py" "$run" --rings >"$dest/rings.jsonl"
  "$PY" "$ROOT/benchmarks/explorer_probe.py" "$run" >"$dest/explorer.jsonl"
  "$PY" "$ROOT/benchmarks/distance_probe.py" "$run" >"$dest/distance.jsonl"
  echo "measured $name"
done
"$PY" "$ROOT/benchmarks/maze_coverage.py" "$OUT/coverage.png" "$@" \
  --at 5000 10000 15000 20000 25000 --random "$RANDOM_STEPS" --json "$OUT/coverage.json"

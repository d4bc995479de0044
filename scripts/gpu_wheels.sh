#!/usr/bin/env bash
# Downloads, here, the wheels that scripts/gpu_check.sh installs on the GPU machine: the packages
# peg imports that the machine's image lacks (gymnasium and tyro with their own needs; the image
# has torch, numpy, pyyaml, rich, tensorboard, matplotlib, imageio, scipy, scikit-learn, pytest,
# pytest-timeout and hypothesis). Pure-Python wheels for Python 3.12, at the versions of .venv
# (the ones the test suite passes with), into the ignored folder wheels/gpu (about 1 MiB).
# Usage: bash scripts/gpu_wheels.sh   (then carry wheels/gpu with the GPU command)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
PY=.venv/bin/python
[ -x "$PY" ] || { echo "gpu_wheels.sh: .venv is missing; run bash scripts/bootstrap.sh first" >&2; exit 2; }
PACKAGES=(gymnasium farama-notifications tyro docstring-parser typeguard)
specs=()
for name in "${PACKAGES[@]}"; do
  specs+=("$name==$("$PY" -c "import importlib.metadata as m, sys; print(m.version(sys.argv[1]))" "$name")")
done
rm -rf wheels/gpu
mkdir -p wheels/gpu
"$PY" -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 -d wheels/gpu "${specs[@]}"
ls wheels/gpu
du -sh wheels/gpu

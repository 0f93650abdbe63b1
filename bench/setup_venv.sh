#!/usr/bin/env bash
# Create (idempotently) bench/.venv with the PyTorch reference dependencies.
#
#   bash bench/setup_venv.sh
#
# Installs torch==2.5.1 and numpy from PyPI. If a directory of pre-downloaded
# wheels exists (default /tmp/whl, override with BENCH_WHEEL_DIR) it is passed
# to pip as --find-links so a cached torch wheel is reused; without it pip
# simply downloads from PyPI. Not part of CI.
#
# Note: the PyPI Linux x86_64 torch 2.5.1 wheel is the CUDA build and pulls in
# the nvidia-*-cu12 runtime wheels (a few GB). The benchmark only uses the CPU.
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
VENV="$HERE/.venv"
TORCH_VERSION="${BENCH_TORCH_VERSION:-2.5.1}"
WHEEL_DIR="${BENCH_WHEEL_DIR:-/tmp/whl}"
PYTHON="${PYTHON:-python3}"

if [ ! -x "$VENV/bin/python" ]; then
    echo "creating $VENV"
    "$PYTHON" -m venv "$VENV"
fi

PY="$VENV/bin/python"

# Already satisfied? Then do nothing (idempotent, no network).
if "$PY" - "$TORCH_VERSION" <<'EOF' 2>/dev/null; then
import sys
import numpy  # noqa: F401
import torch
want = sys.argv[1]
sys.exit(0 if torch.__version__.split("+")[0] == want else 1)
EOF
    echo "bench/.venv already has torch $TORCH_VERSION and numpy; nothing to do"
    exit 0
fi

PIP_ARGS=()
if [ -d "$WHEEL_DIR" ]; then
    PIP_ARGS+=(--find-links "$WHEEL_DIR")
fi

"$PY" -m pip install ${PIP_ARGS[@]+"${PIP_ARGS[@]}"} "torch==$TORCH_VERSION" numpy

"$PY" -c 'import torch, numpy; print("torch", torch.__version__, "numpy", numpy.__version__)'

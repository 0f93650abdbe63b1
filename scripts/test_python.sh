#!/usr/bin/env bash
# Builds the `maple_rs` Python package (crates/maple-py, PyO3 + maturin) and runs its pytest
# suite (crates/maple-py/tests) in a virtual environment of pinned packages. Idempotent: the
# venv (target/py-venv, or $MAPLE_PY_VENV) is made once and reinstalled only when the pins
# below change; the Rust build is incremental. Extra arguments go to pytest, e.g.
#   scripts/test_python.sh -k gymnasium -s
#
# Needs python3 (>= 3.9, with venv and pip) and PyPI; MuJoCo comes from scripts/setup_mujoco.sh
# (run here first) for linking, and at run time from the `mujoco` wheel in the venv, which the
# extension finds through its rpath `$ORIGIN/../mujoco` (checked below with ldd).
set -euo pipefail
cd "$(dirname "$0")/.."
# The package must find MuJoCo the way an installed wheel does, through its rpath into the
# venv's `mujoco` wheel — not through a library path a caller set (scripts/test.sh exports one
# to the repository's copy for the Rust doctests).
unset LD_LIBRARY_PATH

PY="${PYTHON:-python3}"
VENV="${MAPLE_PY_VENV:-target/py-venv}"
WHEELS="target/py-wheels"
# The test environment. gymnasium's MuJoCo environments import imageio; h5py writes the
# D4RL-layout files the dataset tests read both ways; onnx checks and onnxruntime runs the
# models of `maple export` (test_onnx.py); tensorboard's event reader reads `maple train`'s
# event files (test_tensorboard.py).
PINS=(
    maturin==1.16.0
    numpy==2.4.6
    pytest==9.2.0
    gymnasium==1.4.0
    mujoco==3.17.0
    h5py==3.16.0
    imageio==2.38.2
    onnx==1.23.2
    onnxruntime==1.31.1
    tensorboard==2.21.0
)

scripts/setup_mujoco.sh

if [[ ! -x "$VENV/bin/python" ]]; then
    echo "test_python: creating $VENV"
    "$PY" -m venv "$VENV"
fi
STAMP="$VENV/.maple-pins"
if [[ "$(cat "$STAMP" 2>/dev/null || true)" != "${PINS[*]}" ]]; then
    echo "test_python: installing ${PINS[*]}"
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check "${PINS[@]}"
    echo "${PINS[*]}" > "$STAMP"
fi

# The `maple` command line: the tests compare its messages and runs with the package's.
cargo build --release --locked -p maple-cli

# The wheel (a plain `linux` tag, no auditwheel repair, Cargo.lock's versions: see
# crates/maple-py/pyproject.toml), installed like any wheel.
mkdir -p "$WHEELS"
rm -f "$WHEELS"/maple_rs-*.whl
"$VENV/bin/maturin" build --release --manifest-path crates/maple-py/Cargo.toml --out "$WHEELS"
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --force-reinstall \
    --no-deps "$WHEELS"/maple_rs-*.whl

# The installed extension must find the venv's libmujoco.so.3.17.0, not the repository's.
SITE="$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["platlib"])')"
EXT="$(ls "$SITE"/maple_rs/_native*.so)"
LINKED="$(ldd "$EXT")"
if [[ "$LINKED" != *"libmujoco.so.3.17.0 => $SITE/maple_rs/../mujoco/libmujoco.so.3.17.0"* ]]; then
    echo "test_python: $EXT does not resolve libmujoco.so.3.17.0 in $SITE/mujoco:" >&2
    echo "$LINKED" >&2
    exit 1
fi

"$VENV/bin/python" -m pytest \
    crates/maple-py/tests "$@"

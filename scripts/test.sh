#!/usr/bin/env bash
# The project's whole test suite: MuJoCo setup, formatting, lints, docs (broken links are
# errors), then every crate's tests (optimised test profile), the Python package's tests
# (scripts/test_python.sh) and the Slurm test. Needs the Rust toolchain, crates.io, python3
# with venv and pip, and PyPI (MuJoCo's wheel is only unzipped, scripts/setup_mujoco.sh; the
# Python tests install pinned packages into target/py-venv); idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup_mujoco.sh  # MuJoCo 3.17.0 + Gymnasium XMLs for maple-env (PyPI wheels; idempotent)
cargo fmt --all -- --check
cargo clippy --workspace --all-targets --locked -- -D warnings
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --locked
# maple-train without MuJoCo: the run driver, the offline algorithms and the conformance
# harness build and run on the drift probe, with no libmujoco in the dependency graph.
if cargo tree -p maple-train --no-default-features --locked | grep -q mujoco; then
    echo "maple-train --no-default-features still depends on MuJoCo" >&2
    exit 1
fi
cargo clippy -p maple-train --no-default-features --all-targets --locked -- -D warnings
cargo test -p maple-train --no-default-features --locked
# Test binaries find libmujoco through their rpath; doctests are linked in temporary folders
# the rpath does not reach, so they get the library path (maple-train's crate example trains
# MAPLE and links MuJoCo).
export LD_LIBRARY_PATH="$PWD/third_party/mujoco/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
cargo test --workspace --locked
# The `maple_rs` Python package (crates/maple-py) and the Python-side checks of `maple export`
# (onnxruntime) and the TensorBoard files: a venv of pinned PyPI packages in target/py-venv,
# the wheel built by maturin, pytest (docs/PYTHON.md).
scripts/test_python.sh
# `maple sweep submit` against a real single-node Slurm (Debian's slurm-wlm with munge, no
# systemd: scripts/slurm/start.sh installs and starts it in about 20 s). Where it cannot be
# started (not root, no apt-get, no Debian packages), the Slurm test is reported as skipped,
# never passed.
if [[ $(id -u) == 0 ]] && command -v apt-get > /dev/null && scripts/slurm/start.sh; then
    trap 'scripts/slurm/stop.sh > /dev/null' EXIT
    MAPLE_SLURM=1 cargo test -p maple-cli --locked --test slurm
else
    echo "SLURM TEST SKIPPED: Slurm could not be started on this machine (needs root, apt-get" \
         "and Debian's munge/slurmctld/slurmd/slurm-client; see the messages above)" >&2
fi

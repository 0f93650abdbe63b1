#!/usr/bin/env bash
# The project's whole test suite: MuJoCo setup, formatting, lints, docs (broken links are
# errors), then every crate's tests
# (optimised test profile). Needs the Rust toolchain, crates.io and pip (PyPI wheels are only
# unzipped, see scripts/setup_mujoco.sh); idempotent.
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

#!/usr/bin/env bash
# The reduced walker2d dataset of scripts/f5_demo.sh and scripts/table2_reduced.sh: the whole
# 150,000-step stream of a fast 64x64 online SAC run (the quickstart's configuration on
# walker2d), deterministic for its seed. Idempotent: an existing file is kept.
#   scripts/walker2d_replay.sh OUT.hdf5     (M = binary, THREADS = engine threads, default 1)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=$1
M=${M:-./target/release/maple}
T=${THREADS:-1}
if [[ ! -f $OUT ]]; then
  mkdir -p "$(dirname "$OUT")"
  "$M" --threads "$T" collect --env walker2d --kind full-replay --train-steps 150000 \
      --hidden 64,64 --update-every 2 --batch-size 128 --start-steps 5000 --seed 0 --out "$OUT"
fi

#!/usr/bin/env bash
# Appendix F.5 on a reduced-budget Walker2d MAPLE run, end to end in one session on one core:
# a fast SAC stream as the dataset (the quickstart's configuration on walker2d, 150k steps),
# a 7-member ensemble, MAPLE at the reduced budget of docs/RESULTS.md's grid (GRU 64 / [64, 64],
# 20 epochs x 250 updates, 5,000 rollouts per epoch), then `maple context` with the appendix's
# settings (10,000 states x 10 steps in each member, 1000-step deployment episodes, hidden
# state replaced at 200, 400, 600). Idempotent: finished steps are skipped.
#   scripts/f5_demo.sh [ROOT]     (default runs/f5; M overrides the binary, THREADS the threads)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=${1:-runs/f5}
M=${M:-./target/release/maple}
T=${THREADS:-1}
mkdir -p "$ROOT"
data=$ROOT/walker2d-replay.hdf5
M="$M" THREADS="$T" scripts/walker2d_replay.sh "$data"
run=$ROOT/maple-s0
if [[ ! -f $run/checkpoints/agent.safetensors ]]; then
  "$M" --threads "$T" train --algo maple --dataset "$data" --env walker2d --models 7 \
      --dynamics-seed 0 --dynamics-max-epochs 20 --seed 0 --reduced --epochs 20 --updates 250 \
      --rollout-batch 5000 --eval-episodes 5 --set eval_max_steps=1000 \
      --set model_pool_rows=50000 --out "$run" --quiet
fi
# The appendix's settings; this reduced policy falls after about 180 steps, so the
# disturbances of 200/400/600 never happen: a second pass disturbs at 60, 100 and 140.
"$M" --threads "$T" context "$run" --members 7
"$M" --threads "$T" context "$run" --members 7 --disturb 60,100,140 --out "$run/context-early"
"$M" --threads "$T" context "$run" --members 7 --disturb 60,100,140 --disturb-kind random \
    --out "$run/context-early-random"
# The official code's `vis` reading (docs/ALGORITHM.md F.5): deterministic acting, each member's
# mean, the dataset's stored hidden states, every unit set to -4, 20 episodes per curve.
"$M" --threads "$T" context "$run" --members 7 --reference --out "$run/context-reference"

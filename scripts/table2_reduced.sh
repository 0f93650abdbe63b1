#!/usr/bin/env bash
# Table 2 (Appendix F.6) at a reduced budget, end to end on one core: the five algorithms of
# the table — OSI-MAPLE (`maple`), VariBAD-MAPLE, VariBAD, SAC (`sac-offline`), MOPO — on the
# walker2d fast-SAC dataset of scripts/f5_demo.sh (150k steps, "replay" = Table 2's "mixed"),
# the same 7-member ensemble for every model-based one (fitted once, copied), the reduced
# budget of f5_demo.sh (GRU 64 / [64, 64], 20 epochs x 250 updates, 5,000 rollouts of H steps
# per epoch), then `maple report`, whose table prints the paper's Table 2 cells beside ours.
# VariBAD rolls out whole 1000-step episodes (config::VARIBAD_HORIZON) stored in windows of 50
# (VARIBAD_BPTT_WINDOW): 50 rollouts keep its model steps per epoch equal to the others'
# 5,000 x 10, and a pool of 10,000 windows of 50 holds as many steps as their 50,000 of 10.
# Idempotent: finished runs are skipped.
#   scripts/table2_reduced.sh [ROOT] [SEEDS...]   (default runs/t2, seed 0; M = binary,
#   THREADS = engine threads, default 1)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=${1:-runs/t2}
shift || true
SEEDS=${*:-0}
M=${M:-./target/release/maple}
T=${THREADS:-1}
mkdir -p "$ROOT"
data=$ROOT/walker2d-replay.hdf5
M="$M" THREADS="$T" scripts/walker2d_replay.sh "$data"
common=(--dataset "$data" --env walker2d --models 7 --dynamics-seed 0 --dynamics-max-epochs 20
        --reduced --epochs 20 --updates 250 --eval-episodes 5 --set eval_max_steps=1000 --quiet)
for seed in $SEEDS; do
  for algo in maple varibad-maple varibad mopo sac-offline; do
    run=$ROOT/$algo-s$seed
    [[ -f $run/checkpoints/agent.safetensors ]] && continue
    # One ensemble for all: the first model-based run fits it, the others reuse a copy.
    if [[ $algo != sac-offline && ! -d $run/dynamics && -d $ROOT/maple-s0/dynamics ]]; then
      mkdir -p "$run" && cp -r "$ROOT/maple-s0/dynamics" "$run/dynamics"
    fi
    case $algo in
      varibad) budget=(--rollout-batch 50 --set model_pool_rows=10000) ;;
      # MOPO's per-task row needs a kind; a full replay of a SAC run is closest to "mixed".
      mopo) budget=(--rollout-batch 5000 --set model_pool_rows=50000 --kind medium-replay) ;;
      sac-offline) budget=() ;;
      *) budget=(--rollout-batch 5000 --set model_pool_rows=50000) ;;
    esac
    echo "$(date -u +%H:%M:%S) $algo seed $seed"
    "$M" --threads "$T" train --algo "$algo" "${common[@]}" "${budget[@]}" --seed "$seed" \
        --out "$run"
  done
done
"$M" --threads "$T" report "$ROOT"/*-s[0-9]* --out "$ROOT/report"

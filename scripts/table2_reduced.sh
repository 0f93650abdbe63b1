#!/usr/bin/env bash
# Table 2 (Appendix F.6) at a reduced budget, end to end on one core: the five algorithms of
# the table — OSI-MAPLE (`maple`), VariBAD-MAPLE, VariBAD, SAC (`sac-offline`), MOPO — on
# walker2d-medium-replay (Table 2's "mixed"; the D4RL-protocol file of scripts/collect_d4rl.sh,
# which the campaign installs from ../shared/datasets/ into campaign/data/), the same 7-member
# ensemble for every model-based one (fitted once by the first of them into ROOT/ensembles,
# `maple train --ensemble-store`, and linked into the others), a reduced budget (GRU 64 /
# [64, 64], 20 epochs x 250 updates, 5,000 rollouts of H = 10 per epoch into a 50,000-window
# pool, 5 evaluation episodes per epoch), then `maple report`, whose table prints the paper's
# Table 2 cells beside ours.
# VariBAD rolls out whole 1000-step episodes (config::VARIBAD_HORIZON) stored in windows of 50
# (VARIBAD_BPTT_WINDOW): 50 rollouts keep its model steps per epoch equal to the others'
# 5,000 x 10, and a pool of 10,000 windows of 50 holds as many steps as their 50,000 of 10.
# Idempotent: finished runs are skipped, interrupted ones resume from their checkpoints.
#   scripts/table2_reduced.sh [ROOT] [SEEDS...]   (default runs/t2, seed 0; M = binary,
#   THREADS = engine threads, default 1; DATA = the dataset)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=${1:-runs/t2}
shift || true
SEEDS=${*:-0}
M=${M:-./target/release/maple}
T=${THREADS:-1}
camp=${MAPLE_CAMPAIGN:-campaign}
data=${DATA:-$camp/data/walker2d-medium-replay.hdf5}
[[ -f $data ]] || {
  echo "table2_reduced: $data missing: scripts/long_jobs.sh installs it from ../shared/datasets/," \
       "scripts/collect_d4rl.sh makes it" >&2
  exit 2
}
mkdir -p "$ROOT"
common=(--dataset "$data" --env walker2d --kind medium-replay --models 7 --dynamics-seed 0
        --epochs 20 --updates 250 --eval-episodes 5 --checkpoint-every 5 --quiet
        --set rnn_hidden=64 --set "mlp_hidden=[64, 64]" --ensemble-store "$ROOT/ensembles")
for seed in $SEEDS; do
  for algo in maple varibad-maple varibad mopo sac-offline; do
    run=$ROOT/$algo-s$seed
    [[ -f $run/checkpoints/agent.safetensors ]] && continue
    case $algo in
      varibad) budget=(--rollout-batch 50 --set model_pool_rows=10000) ;;
      sac-offline) budget=() ;;
      *) budget=(--rollout-batch 5000 --set model_pool_rows=50000) ;;
    esac
    echo "$(date -u +%H:%M:%S) $algo seed $seed"
    "$M" --threads "$T" train --algo "$algo" "${common[@]}" "${budget[@]}" --seed "$seed" \
        --out "$run"
  done
done
runs=()
for seed in $SEEDS; do
  for algo in maple varibad-maple varibad mopo sac-offline; do runs+=("$ROOT/$algo-s$seed"); done
done
"$M" --threads "$T" report "${runs[@]}" --out "$ROOT/report"

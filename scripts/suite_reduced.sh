#!/usr/bin/env bash
# The comparison suite beside MAPLE at the reduced budget of scripts/table2_reduced.sh: MAPLE,
# MOPO and offline SAC with TD3+BC, IQL, CQL, COMBO and MOBILE on walker2d-medium-replay (the
# D4RL-protocol file the campaign installs into campaign/data/), every model-based run on one
# 7-member ensemble (`--models 7 --dynamics-seed 0`, shared through ROOT/ensembles), GRU 64 /
# [64, 64] networks for all, 20 epochs x 250 updates, 5 evaluation episodes per epoch; MAPLE
# and MOPO roll out 5,000 starts per epoch into a 50,000-window pool as in table2_reduced.sh,
# COMBO and MOBILE 5,000 starts of their own walker2d-medium-replay row (H = 1) into a buffer
# of five epochs. Each algorithm keeps its own per-task constants otherwise. Then `maple report`,
# whose `published` column prints each paper's D4RL-v2 number. Idempotent: finished runs are
# skipped, interrupted ones resume from their checkpoints.
#   scripts/suite_reduced.sh [ROOT] [SEEDS...]   (default runs/suite, seed 0; M = binary,
#   THREADS = engine threads, default 1; DATA = the dataset; ALGOS = the algorithms; SET = one
#   more `--set key=value` for every run, e.g. SET=iql.init=torch_linear;
#   ENSEMBLE = a fitted ensemble's folder of the same data and settings, e.g. the dynamics/ of
#   a table2_reduced.sh run, linked into each model-based run instead of fitting one)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=${1:-runs/suite}
shift || true
SEEDS=${*:-0}
M=${M:-./target/release/maple}
T=${THREADS:-1}
ALGOS=${ALGOS:-maple mopo sac-offline td3bc iql cql combo mobile}
data=${DATA:-${MAPLE_CAMPAIGN:-campaign}/data/walker2d-medium-replay.hdf5}
if [[ ! -f $data ]]; then
  echo "suite_reduced: $data missing (scripts/long_jobs.sh installs it from ../shared/datasets/)" >&2
  exit 2
fi
mkdir -p "$ROOT"
shared=(--dataset "$data" --env walker2d --kind medium-replay --models 7 --dynamics-seed 0
        --epochs 20 --updates 250 --eval-episodes 5 --checkpoint-every 5 --quiet
        --set "mlp_hidden=[64, 64]" --ensemble-store "$ROOT/ensembles")
runs=()
for seed in $SEEDS; do
  for algo in $ALGOS; do
    out=$ROOT/$algo-s$seed
    runs+=("$out")
    [[ -f $out/checkpoints/agent.safetensors ]] && continue
    case $algo in
      maple | mopo) extra=(--set rnn_hidden=64 --rollout-batch 5000 --set model_pool_rows=50000) ;;
      combo | mobile) extra=(--rollout-batch 5000 --set model_pool_rows=25000) ;;
      *) extra=() ;;
    esac
    if [[ -n ${ENSEMBLE:-} && $algo =~ ^(maple|mopo|combo|mobile)$ && ! -e $out/dynamics ]]; then
      mkdir -p "$out/dynamics"
      ln "$ENSEMBLE"/{config.json,fit_report.json,ensemble.safetensors} "$out/dynamics/"
    fi
    echo "$(date -u +%H:%M:%S) $algo seed $seed"
    [[ -n ${SET:-} ]] && extra+=(--set "$SET")
    "$M" --threads "$T" train --algo "$algo" "${shared[@]}" "${extra[@]}" --seed "$seed" --out "$out"
  done
done
"$M" --threads "$T" report "${runs[@]}" --out "$ROOT/report"

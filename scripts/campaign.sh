#!/usr/bin/env bash
# The results campaign of docs/RESULTS.md: MAPLE against MOPO (and MOPO-loose, offline SAC) at
# the paper's settings (`paper` preset: 20 members / 14 elites, 50,000 rollouts and 1000 updates
# per epoch, 1000 epochs) on the D4RL-protocol datasets of scripts/collect_d4rl.sh.
#
#   scripts/campaign.sh STAGE DATASET...     e.g. scripts/campaign.sh 100 walker2d-medium-replay
#
# Every run is configured for the paper's 1000 epochs and trained in budget stages: this call
# takes each run of each DATASET up to STAGE epochs (`maple train --until-epoch STAGE`), so all
# cells reach 100 epochs before any reaches 200. A run continues where it stopped (the same
# command resumes it bitwise from its newest checkpoint, every 5 epochs). Order per dataset:
# MAPLE and MOPO seeds 0-2 first, then MOPO-loose and offline SAC seeds 0-2 (ALL=0 skips those).
# One ensemble per dataset and member count (20 for MAPLE / MOPO-loose, 7 for MOPO), fitted once
# with dynamics seed 0 and copied into each run, where `maple train` recognises and loads it.
#
# One run at a time, one thread; for two cores start two copies: a run (or fit) another copy
# holds is skipped (flock), so the copies share out the cells:
#   nohup nice -n 19 scripts/campaign.sh 100 walker2d-medium-replay > $HOME/maple-campaign/logs/campaign-a.log 2>&1 &
#   nohup nice -n 19 scripts/campaign.sh 100 walker2d-medium-replay > $HOME/maple-campaign/logs/campaign-b.log 2>&1 &
# Files live in MAPLE_CAMPAIGN (default $HOME/maple-campaign): data/ (from collect_d4rl.sh),
# ens/<dataset>-m<K>/, runs/<dataset>/<algo>-s<seed>/, locks/. The binary is copied to
# bin/campaign/ at the first start and reused, so resumed runs continue with the same code.
# The report: maple report $HOME/maple-campaign/runs/<dataset>/* --out docs/img/campaign-<dataset>
set -euo pipefail
cd "$(dirname "$0")/.."
stage=${1:?usage: campaign.sh STAGE DATASET...}
shift
[[ $# -gt 0 ]] || { echo "usage: campaign.sh STAGE DATASET..." >&2; exit 2; }
root=${MAPLE_CAMPAIGN:-$HOME/maple-campaign}
threads=${THREADS:-1}
all=${ALL:-1}
seeds=${SEEDS:-0 1 2}
maple_models=${MAPLE_MODELS:-20}   # MAPLE and MOPO-loose (the paper's 20 / 14 elites)
mopo_models=${MOPO_MODELS:-7}      # MOPO (its 7 / 5)
# Smoke tests and custom budgets only (they change the runs' identity): extra `maple train`
# arguments, and the matching `maple dynamics fit` ones (e.g. --dynamics-max-epochs 2 / --max-epochs 2).
read -r -a extra <<< "${EXTRA:-}"
read -r -a fit_extra <<< "${FIT_EXTRA:-}"
mkdir -p "$root/locks" "$root/logs" "$root/ens" "$root/runs"
bin="$root/bin/campaign/maple"
if [[ ! -x "$bin" ]]; then
  exec 9>"$root/locks/bin.lock"
  flock 9
  if [[ ! -x "$bin" ]]; then
    scripts/setup_mujoco.sh
    cargo build --release --locked -p maple-cli
    if [[ ! -d "$root/third_party/mujoco" ]]; then
      tmp="$(mktemp -d "$root/.mujoco.XXXXXX")"
      mkdir -p "$tmp/mujoco" "$root/third_party"
      cp -r third_party/mujoco/lib third_party/mujoco/assets "$tmp/mujoco/"
      mv -T "$tmp/mujoco" "$root/third_party/mujoco" 2>/dev/null || true
      rm -rf "$tmp"
    fi
    mkdir -p "$(dirname "$bin")"
    cp target/release/maple "$bin.tmp" && mv "$bin.tmp" "$bin"
    git rev-parse --short=12 HEAD > "$(dirname "$bin")/revision"
  fi
  exec 9>&-
fi
export MAPLE_MUJOCO_ASSETS="$root/third_party/mujoco/assets"
maple() { "$bin" --threads "$threads" "$@"; }

# ensure_ensemble DATASET K: fits (once) the K-member ensemble of DATASET into ens/.
ensure_ensemble() {
  local ds=$1 k=$2 dir="$root/ens/$1-m$2"
  [[ -f "$dir/dynamics/ensemble.safetensors" ]] && return 0
  echo "campaign: fitting the $k-member ensemble of $ds"
  # Another copy fitting it: exit 75, and the cells that need it are skipped (this copy goes on
  # to cells of other ensembles instead of waiting; a later stage call trains them).
  flock -n -E 75 "$root/locks/ens-$ds-m$k.lock" \
    "$bin" --threads "$threads" dynamics fit --dataset "$root/data/$ds.hdf5" --models "$k" \
    --seed 0 --out "$dir" --quiet "${fit_extra[@]}"
}

# cell DATASET ALGO SEED: one run up to the stage, unless another copy holds it.
cell() {
  local ds=$1 algo=$2 seed=$3
  local env=${ds%%-*} out="$root/runs/$ds/$algo-s$seed" k=$maple_models
  [[ $algo == mopo ]] && k=$mopo_models
  if [[ $algo != sac-offline ]]; then
    local fit=0
    ensure_ensemble "$ds" "$k" || fit=$?
    if [[ $fit == 75 ]]; then
      echo "campaign: $ds $algo seed $seed skipped: another copy is fitting its $k-member ensemble"
      return 0
    elif [[ $fit != 0 ]]; then
      echo "campaign: $ds $algo seed $seed skipped: its ensemble fit FAILED (exit $fit)"
      return 0
    fi
    if [[ ! -f "$out/dynamics/ensemble.safetensors" ]]; then
      mkdir -p "$out/dynamics"
      cp "$root/ens/$ds-m$k/dynamics/"* "$out/dynamics/"
    fi
  fi
  mkdir -p "$out"
  echo "campaign: $ds $algo seed $seed -> epoch $stage ($(date -u +%H:%M:%S))"
  local rc=0
  flock -n -E 75 "$root/locks/run-$ds-$algo-s$seed.lock" \
    "$bin" --threads "$threads" train --algo "$algo" --env "$env" \
    --dataset "$root/data/$ds.hdf5" --seed "$seed" --dynamics-seed 0 --checkpoint-every 5 \
    --models "$k" \
    --out "$out" --until-epoch "$stage" "${extra[@]}" \
    || rc=$?
  case $rc in
    0) ;;
    75) echo "campaign: $ds $algo seed $seed is being trained by another copy: skipped" ;;
    *) echo "campaign: $ds $algo seed $seed FAILED (exit $rc); going on" ;;
  esac
}

for ds in "$@"; do
  # A medium-replay file is final the moment SAC reaches the medium level (collect_d4rl.sh
  # writes it beside the policies then, and copies it here only after the whole SAC run).
  task=${ds%%-*}
  early="$root/data/$task-expert.policies/medium-replay.hdf5"
  if [[ ! -f "$root/data/$ds.hdf5" && $ds == *-medium-replay && -f $early ]]; then
    cp "$early" "$root/data/.$ds.tmp" && mv "$root/data/.$ds.tmp" "$root/data/$ds.hdf5"
  fi
  [[ -f "$root/data/$ds.hdf5" ]] || { echo "campaign: $root/data/$ds.hdf5 missing (scripts/collect_d4rl.sh)"; continue; }
  for algo in maple mopo; do for seed in $seeds; do cell "$ds" "$algo" "$seed"; done; done
  if [[ $all == 1 ]]; then
    for algo in mopo-loose sac-offline; do for seed in $seeds; do cell "$ds" "$algo" "$seed"; done; done
  fi
done
echo "campaign: stage $stage done for $* ($(date -u +%H:%M:%S))"

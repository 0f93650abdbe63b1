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
# MAPLE and MOPO seeds 0-2 first, then MOPO-loose and offline SAC seeds 0-2 (ALL=0 skips those;
# ALGOS="mopo sac-offline" runs just those algorithms, in that order).
# One ensemble per dataset and member count (20 for MAPLE / MOPO-loose, 7 for MOPO), fitted once
# with dynamics seed 0 and copied into each run, where `maple train` recognises and loads it.
#
# One run at a time, one thread; for two cores start two copies: a run (or fit) another copy
# holds is skipped (flock), so the copies share out the cells:
#   nohup nice -n 19 scripts/campaign.sh 100 walker2d-medium-replay > campaign/logs/campaign-a.log 2>&1 &
#   nohup nice -n 19 scripts/campaign.sh 100 walker2d-medium-replay > campaign/logs/campaign-b.log 2>&1 &
# Exit status: 0 when every cell reached STAGE, 75 when some cell was left to another copy (it held
# the cell or was fitting its ensemble: call again later), 1 when a cell failed.
# Files live in MAPLE_CAMPAIGN (default campaign/ in the work tree, an ignored folder, so they
# outlive a replaced machine as long as the work tree does): data/ (from
# ../shared/datasets/install.sh or collect_d4rl.sh),
# ens/<dataset>-m<K>/, runs/<dataset>/<algo>-s<seed>/, locks/. The binary is copied to
# bin/campaign/ at the first start and reused, so resumed runs continue with the same code.
# The small files of every run go to docs/campaign/ (scripts/campaign_snapshot.sh), and the report
# is made from those alone (scripts/campaign_report.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
stage=${1:?usage: campaign.sh STAGE DATASET...}
shift
[[ $# -gt 0 ]] || { echo "usage: campaign.sh STAGE DATASET..." >&2; exit 2; }
root=${MAPLE_CAMPAIGN:-$PWD/campaign}
threads=${THREADS:-1}
all=${ALL:-1}
algos=${ALGOS:-}
if [[ -z $algos ]]; then
  algos="maple mopo"
  [[ $all == 1 ]] && algos="$algos mopo-loose sac-offline"
fi
left=0     # cells left to another copy
failed=0   # cells that failed
seeds=${SEEDS:-0 1 2}
maple_models=${MAPLE_MODELS:-20}   # MAPLE and MOPO-loose (the paper's 20 / 14 elites)
mopo_models=${MOPO_MODELS:-7}      # MOPO (its 7 / 5)
# Smoke tests and custom budgets only (they change the runs' identity): extra `maple train`
# arguments, and the matching `maple dynamics fit` ones (e.g. --dynamics-max-epochs 2 / --max-epochs 2).
read -r -a extra <<< "${EXTRA:-}"
read -r -a fit_extra <<< "${FIT_EXTRA:-}"
# The official stopping rule (stop after 5 epochs in which no member's holdout MSE improved at
# all) need not end with 20 members: walker2d-medium-replay's 20-member fit still had members
# improving at epoch 300, while its 14 elites' mean holdout MSE moved by 0.17 % over epochs
# 300-309 (0.2534 -> 0.2530). The campaign caps every fit at this many epochs (the members'
# best snapshots are kept, as at an early stop; the cap is not part of the fit's identity, so
# a fit in progress continues under it).
fit_max_epochs=${FIT_MAX_EPOCHS:-310}
mkdir -p "$root/locks" "$root/logs" "$root/ens" "$root/runs"
# The comparison suite (td3bc, iql, cql, combo, mobile) came after the pinned binary: its cells
# run on a second pin, bin/suite/, built the same way at its first use.
pin=campaign
[[ " $algos " =~ \ (td3bc|iql|cql|combo|mobile)\  ]] && pin=suite
bin="$root/bin/$pin/maple"
if [[ ! -x "$bin" ]]; then
  exec 9>"$root/locks/bin-$pin.lock"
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
    --seed 0 --out "$dir" --quiet --max-epochs "$fit_max_epochs" "${fit_extra[@]}"
}

# cell DATASET ALGO SEED: one run up to the stage, unless another copy holds it.
cell() {
  local ds=$1 algo=$2 seed=$3
  local env=${ds%%-*} out="$root/runs/$ds/$algo-s$seed" k=$maple_models fit_args=()
  [[ $algo == mopo ]] && k=$mopo_models
  # The model-free ones fit nothing; COMBO and MOBILE roll out MAPLE's ensemble.
  if [[ ! $algo =~ ^(sac-offline|td3bc|iql|cql)$ ]]; then
    local fit=0
    ensure_ensemble "$ds" "$k" || fit=$?
    if [[ $fit == 75 ]]; then
      echo "campaign: $ds $algo seed $seed skipped: another copy is fitting its $k-member ensemble"
      left=1
      return 0
    elif [[ $fit != 0 ]]; then
      echo "campaign: $ds $algo seed $seed skipped: its ensemble fit FAILED (exit $fit)"
      failed=1
      return 0
    fi
    if [[ ! -f "$out/dynamics/ensemble.safetensors" ]]; then
      mkdir -p "$out/dynamics"
      cp "$root/ens/$ds-m$k/dynamics/"* "$out/dynamics/"
    fi
    # The run asks for the settings the shared ensemble was fitted with (a capped fit records
    # its cap; asking without it would not match, and the run would fit its own).
    local cap
    cap=$(sed -n 's/^ *"max_epochs": *\([0-9][0-9]*\),*$/\1/p' "$root/ens/$ds-m$k/dynamics/config.json")
    if [[ -n $cap ]]; then
      fit_args=(--dynamics-max-epochs "$cap")
    fi
  fi
  mkdir -p "$out"
  echo "campaign: $ds $algo seed $seed -> epoch $stage ($(date -u +%H:%M:%S))"
  local rc=0
  flock -n -E 75 "$root/locks/run-$ds-$algo-s$seed.lock" \
    "$bin" --threads "$threads" train --algo "$algo" --env "$env" \
    --dataset "$root/data/$ds.hdf5" --seed "$seed" --dynamics-seed 0 --checkpoint-every 5 \
    --models "$k" "${fit_args[@]}" \
    --out "$out" --until-epoch "$stage" "${extra[@]}" \
    || rc=$?
  case $rc in
    0) ;;
    75) echo "campaign: $ds $algo seed $seed is being trained by another copy: skipped"; left=1 ;;
    *) echo "campaign: $ds $algo seed $seed FAILED (exit $rc); going on"; failed=1 ;;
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
  # Seed-major: every algorithm gets its seed 0 before any gets seed 1, so a stage cut short
  # still gives one run of each.
  for seed in $seeds; do for algo in $algos; do cell "$ds" "$algo" "$seed"; done; done
done
if [[ $failed == 1 ]]; then
  echo "campaign: stage $stage for $* ($algos): some cell FAILED ($(date -u +%H:%M:%S))"
  exit 1
elif [[ $left == 1 ]]; then
  echo "campaign: stage $stage for $* ($algos): some cells left to another copy ($(date -u +%H:%M:%S))"
  exit 75
fi
echo "campaign: stage $stage done for $* ($algos) ($(date -u +%H:%M:%S))"

#!/usr/bin/env bash
# The D4RL-protocol datasets of docs/DATASETS.md ("D4RL-strength datasets"), one task per call:
#
#   scripts/collect_d4rl.sh walker2d            # or hopper, halfcheetah
#
# One online SAC run per task (reference configuration: 256x256 networks, batch 256, one update
# per step, 10,000 random warm-up steps, 1,000,000 steps, seed 0), checkpointed every 25,000 steps:
# call it again after a kill and it continues to the same bits. From that run:
#   <task>-medium-replay  the training stream up to the first evaluation >= D4RL expert / 3
#                         (written as soon as it is reached, while training goes on)
#   <task>-expert         1M transitions of the best-evaluated snapshot (sampled actions)
#   <task>-medium         1M transitions of the medium snapshot
#   <task>-medium-expert  1M medium + 1M best-snapshot transitions
#   <task>-random         1M transitions of the untrained actor
# Every finished file is skipped; `maple inspect --json` summaries go to docs/datasets/.
#
# Files live in MAPLE_CAMPAIGN, default campaign/ (an ignored folder of the work tree). The binary is copied there at the first start and reused, so a resumed
# run continues with the code that started it. Run it in the background, one thread, niced:
#   nohup nice -n 19 scripts/collect_d4rl.sh walker2d > campaign/logs/collect-walker2d.log 2>&1 &
set -euo pipefail
cd "$(dirname "$0")/.."
task=${1:?usage: collect_d4rl.sh hopper|halfcheetah|walker2d}
root=${MAPLE_CAMPAIGN:-$PWD/campaign}
steps=${STEPS:-1000000}
train_steps=${TRAIN_STEPS:-1000000}
threads=${THREADS:-1}
data="$root/data"
mkdir -p "$data" "$root/logs" "$root/locks" docs/datasets
# One collection per task at a time: a second copy would write the same checkpoint folder.
exec 8>"$root/locks/collect-$task.lock"
if ! flock -n 8; then
  echo "collect_d4rl: $task is being collected by another process; nothing to do"
  exit 0
fi
# The binary finds libmujoco through its rpath ($ORIGIN/../../third_party/mujoco/lib), so it
# sits two folders below a copy of third_party/mujoco.
bin="$root/bin/collect-$task/maple"
if [[ ! -x "$bin" ]]; then
  scripts/setup_mujoco.sh
  cargo build --release --locked -p maple-cli
  # Copied once and never overwritten: a running job has the library mapped.
  if [[ ! -d "$root/third_party/mujoco" ]]; then
    tmp="$(mktemp -d "$root/.mujoco.XXXXXX")"
    mkdir -p "$tmp/mujoco"
    cp -r third_party/mujoco/lib third_party/mujoco/assets "$tmp/mujoco/"
    mkdir -p "$root/third_party"
    mv -T "$tmp/mujoco" "$root/third_party/mujoco" 2>/dev/null || true
    rm -rf "$tmp"
  fi
  mkdir -p "$(dirname "$bin")"
  cp target/release/maple "$bin.tmp" && mv "$bin.tmp" "$bin"
  git rev-parse --short=12 HEAD > "$(dirname "$bin")/revision"
fi
export MAPLE_MUJOCO_ASSETS="$root/third_party/mujoco/assets"
maple() { "$bin" --threads "$threads" "$@"; }
pol="$data/$task-expert.policies"

if [[ ! -f "$data/$task-expert.hdf5" ]]; then
  maple collect --env "$task" --kind expert --seed 0 --train-steps "$train_steps" \
    --steps "$steps" --checkpoint-every 25000 --out "$data/$task-expert.hdf5"
fi
[[ -f "$data/$task-medium-replay.hdf5" ]] || cp "$pol/medium-replay.hdf5" "$data/$task-medium-replay.hdf5"
if [[ ! -f "$data/$task-medium.hdf5" ]]; then
  maple collect --env "$task" --kind medium --policy "$pol/medium.safetensors" --seed 0 \
    --steps "$steps" --out "$data/$task-medium.hdf5"
fi
if [[ ! -f "$data/$task-medium-expert.hdf5" ]]; then
  maple collect --env "$task" --kind medium-expert --policy "$pol/medium.safetensors" \
    --expert-policy "$pol/best.safetensors" --seed 0 --steps "$steps" \
    --out "$data/$task-medium-expert.hdf5"
fi
if [[ ! -f "$data/$task-random.hdf5" ]]; then
  maple collect --env "$task" --kind random --seed 0 --steps "$steps" --out "$data/$task-random.hdf5"
fi
for kind in random medium medium-replay expert medium-expert; do
  maple inspect "$data/$task-$kind.hdf5" --json > "docs/datasets/$task-$kind.json"
done
cp "$pol/curve.csv" "docs/datasets/$task-sac-curve.csv"
echo "collect_d4rl: $task done; summaries in docs/datasets/"

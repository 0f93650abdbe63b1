#!/usr/bin/env bash
# The guard of a refactoring that must change no number: the same small runs of every offline
# algorithm with two `maple` binaries (before and after), compared.
#
#   scripts/numerics_guard.sh OLD_BIN NEW_BIN [WORK_DIR]
#
# For each of the six offline algorithms (maple, mopo, mopo-loose, sac-offline, varibad-maple,
# varibad) on the quickstart's hopper dataset
# (runs/quickstart/hopper-quickstart.hdf5; `scripts/maple quickstart` makes it), reduced budget,
# 3 epochs, a 3-member ensemble fitted for at most 3 epochs, one thread:
#   1. OLD_BIN trains it straight to 3 epochs, NEW_BIN trains it straight to 3 epochs:
#      metrics.csv must be equal except the `time/*` columns;
#   2. OLD_BIN trains it to epoch 2 (`--until-epoch 2`), NEW_BIN resumes that run directory
#      to 3: the old checkpoints must load, and metrics.csv must equal OLD_BIN's straight run.
# Prints one line per check and exits non-zero on the first difference. ALGOS="mopo sac-offline"
# checks only those (a change that touches one family); the default is all six.
set -euo pipefail
cd "$(dirname "$0")/.."
old=$(realpath "${1:?usage: numerics_guard.sh OLD_BIN NEW_BIN [WORK_DIR]}")
new=$(realpath "${2:?usage: numerics_guard.sh OLD_BIN NEW_BIN [WORK_DIR]}")
work=${3:-$(mktemp -d /tmp/numerics-guard.XXXXXX)}
data=runs/quickstart/hopper-quickstart.hdf5
[[ -f $data ]] || { echo "numerics_guard: $data missing (run scripts/maple quickstart once)" >&2; exit 2; }
export LD_LIBRARY_PATH="$PWD/third_party/mujoco/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
mkdir -p "$work"

train() { # BIN ALGO OUT [ARGS...]
  local bin=$1 algo=$2 out=$3
  shift 3
  "$bin" --threads 1 train --algo "$algo" --env hopper --dataset "$data" --kind medium-replay \
    --reduced --epochs 3 --eval-episodes 1 --checkpoint-every 1 --models 3 --dynamics-max-epochs 3 \
    --seed 5 --out "$out" "$@" > "$out.log" 2>&1
}

# metrics.csv without the time/* columns.
untimed() {
  python3 - "$1" <<'EOF'
import csv, sys
rows = list(csv.reader(open(sys.argv[1])))
keep = [i for i, c in enumerate(rows[0]) if not c.startswith("time/")]
for r in rows:
    print(",".join(r[i] for i in keep))
EOF
}

same() { # A B WHAT
  if cmp -s <(untimed "$1") <(untimed "$2"); then
    echo "numerics_guard: same   $3"
  else
    echo "numerics_guard: DIFFER $3"
    diff <(untimed "$1") <(untimed "$2") | head -n 8
    exit 1
  fi
}

for algo in ${ALGOS:-maple mopo mopo-loose sac-offline varibad-maple varibad}; do
  train "$old" "$algo" "$work/$algo-old"
  train "$new" "$algo" "$work/$algo-new"
  same "$work/$algo-old/metrics.csv" "$work/$algo-new/metrics.csv" "$algo: straight runs"
  train "$old" "$algo" "$work/$algo-resumed" --until-epoch 2
  train "$new" "$algo" "$work/$algo-resumed"
  same "$work/$algo-old/metrics.csv" "$work/$algo-resumed/metrics.csv" "$algo: old checkpoint resumed by the new binary"
done
echo "numerics_guard: all equal (runs in $work)"

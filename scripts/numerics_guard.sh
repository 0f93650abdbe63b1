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
#      metrics.csv must be equal in the columns both have, except the `time/*` ones (columns
#      only one binary writes are named, not compared);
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

# Two metrics.csv files (A B) in their common columns but the time/* ones (a binary may
# append columns, as the comparison suite's terms, which the other binary lacks), each as
# "A:" / "B:" lines, and a "note:" line naming the columns only one file has (new diagnostics
# are not a change of numerics).
untimed() {
  python3 - "$1" "$2" <<'EOF'
import csv, sys
a, b = (list(csv.reader(open(p))) for p in sys.argv[1:3])
common = [c for c in a[0] if c in b[0] and not c.startswith("time/")]
for name, rows, other in (("A", a, b), ("B", b, a)):
    extra = [c for c in rows[0] if c not in other[0] and not c.startswith("time/")]
    if extra:
        print(f"note: only in {name}: {' '.join(extra)}")
    at = [rows[0].index(c) for c in common]
    for r in rows:
        print(f"{name}:" + ",".join(r[i] for i in at))
EOF
}

same() { # A B WHAT
  local out
  out=$(untimed "$1" "$2")
  if cmp -s <(grep '^A:' <<< "$out" | cut -c3-) <(grep '^B:' <<< "$out" | cut -c3-); then
    echo "numerics_guard: same   $3"
    grep '^note:' <<< "$out" | sed 's/^/numerics_guard:   /' || true
  else
    echo "numerics_guard: DIFFER $3"
    diff <(grep '^A:' <<< "$out" | cut -c3-) <(grep '^B:' <<< "$out" | cut -c3-) | head -n 8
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

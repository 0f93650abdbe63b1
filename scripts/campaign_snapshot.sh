#!/usr/bin/env bash
# Copies the small files of every campaign run into docs/campaign/, where they are committed and
# from which the report is made (scripts/campaign_report.sh) — so a lost machine costs compute,
# never evidence:
#
#   scripts/campaign_snapshot.sh            # copy (and check) every run of $MAPLE_CAMPAIGN
#   scripts/campaign_snapshot.sh --commit   # the same, then commit docs/campaign/ alone
#
# Per run `runs/<dataset>/<run>/` → `docs/campaign/<dataset>/<run>/`: config.toml, meta.json,
# checkpoints/epoch-NNNN/{progress.json,metrics.csv} of the kept checkpoints,
# metrics.csv, eval*.json, dynamics/fit_report.json. Per dataset: dataset.json (`maple inspect
# --json` of the data) and, per fitted or fitting ensemble, ensembles/m<K>/fit_report.json or the
# unfinished fit's fit_state.json (its epoch, steps and wall seconds).
#
# A run that restarted from the shared inputs after a lost machine must reproduce the committed
# epochs bit for bit: before a metrics.csv is replaced, every committed row is compared with the
# live file's row of the same epoch, in the columns both have but the wall times (`time/*`). A difference is
# reported (exit 3) and that run's committed files are left as they are. A live file with fewer
# rows than the committed one (a restarted run still catching up) is checked on its rows and not
# copied, so the committed evidence never shrinks.
set -euo pipefail
cd "$(dirname "$0")/.."
root=${MAPLE_CAMPAIGN:-$PWD/campaign}
commit=0
[[ ${1:-} == --commit ]] && commit=1
dest=docs/campaign
bin="$root/bin/campaign/maple"
[[ -x $bin ]] || bin=target/release/maple
export MAPLE_MUJOCO_ASSETS="${MAPLE_MUJOCO_ASSETS:-$root/third_party/mujoco/assets}"

# strip FILE OTHER: metrics.csv FILE in the columns OTHER's header has too, without the time/*
# ones (a later binary may append columns, as the comparison suite's terms: the epochs before
# them compare in the columns both files have).
strip() {
  awk -F, 'NR == FNR { if (FNR == 1) for (i = 1; i <= NF; i++) other[$i] = 1; next }
    FNR == 1 { for (i = 1; i <= NF; i++) keep[i] = ($i !~ /^time\//) && ($i in other) }
    { o = ""; for (i = 1; i <= NF; i++) if (keep[i]) o = o (o == "" ? "" : ",") $i; print o }' "$2" "$1"
}

# copy_small SRC DST FILE...: each FILE that exists in SRC, atomically, if it changed.
copy_small() {
  local src=$1 dst=$2 f
  shift 2
  for f in "$@"; do
    [[ -f $src/$f ]] || continue
    mkdir -p "$(dirname "$dst/$f")"
    if ! cmp -s "$src/$f" "$dst/$f"; then
      cp "$src/$f" "$dst/$f.tmp" && mv "$dst/$f.tmp" "$dst/$f"
    fi
  done
}

status=0
# Every dataset with runs or an ensemble (fitted or fitting).
datasets=$( { for d in "$root"/runs/*/; do [[ -d $d ]] && basename "$d"; done
              for e in "$root"/ens/*-m*/; do [[ -d $e ]] && basename "$e" | sed 's/-m[0-9]*$//'; done
            } | sort -u)
for ds in $datasets; do
  dsdir="$root/runs/$ds/"
  mkdir -p "$dest/$ds"
  if [[ ! -f $dest/$ds/dataset.json && -f $root/data/$ds.hdf5 ]]; then
    "$bin" inspect "$root/data/$ds.hdf5" --json > "$dest/$ds/dataset.json.tmp" \
      && mv "$dest/$ds/dataset.json.tmp" "$dest/$ds/dataset.json"
  fi
  for ens in "$root"/ens/"$ds"-m*/; do
    [[ -d $ens ]] || continue
    k=${ens%/}; k=${k##*-m}
    if [[ -f $ens/dynamics/fit_report.json ]]; then
      copy_small "$ens/dynamics" "$dest/$ds/ensembles/m$k" fit_report.json
      rm -f "$dest/$ds/ensembles/m$k/fit_state.json"
    else
      newest=$( (ls -d "$ens"/dynamics/fit_state/epoch-* 2>/dev/null || true) | sort | tail -n 1)
      if [[ -n $newest && -f $newest/state.json ]]; then
        mkdir -p "$dest/$ds/ensembles/m$k"
        cp "$newest/state.json" "$dest/$ds/ensembles/m$k/fit_state.json"
      fi
    fi
  done
  for run in "$dsdir"*/; do
    [[ -f $run/config.toml ]] || continue
    name=$(basename "$run")
    out="$dest/$ds/$name"
    if [[ -f $out/metrics.csv && -f $run/metrics.csv ]]; then
      committed=$(strip "$out/metrics.csv" "$run/metrics.csv")
      live=$(strip "$run/metrics.csv" "$out/metrics.csv")
      nc=$(wc -l <<< "$committed")
      nl=$(wc -l <<< "$live")
      n=$((nc < nl ? nc : nl))
      if [[ $(head -n "$n" <<< "$committed") != "$(head -n "$n" <<< "$live")" ]]; then
        echo "campaign_snapshot: $ds/$name DIFFERS from its committed rows (first $n lines, time/* aside); left as committed" >&2
        status=3
        continue
      fi
      if ((nl < nc)); then
        echo "campaign_snapshot: $ds/$name: $((n - 1)) epochs equal the committed ones; catching up ($((nc - 1)) committed)"
        continue
      fi
      echo "campaign_snapshot: $ds/$name: $((nc - 1)) committed epochs reproduced, $((nl - 1)) now"
    fi
    copy_small "$run" "$out" config.toml meta.json metrics.csv dynamics/fit_report.json
    for e in "$run"eval*.json; do
      [[ -f $e ]] && copy_small "$run" "$out" "$(basename "$e")"
    done
    # Each kept resume checkpoint's small files (its progress: epochs, updates, RNG states; and
    # the metrics it was written with) — a record of what the checkpoint holds, not a way to
    # resume (the pools and weights stay in campaign/); folders of deleted checkpoints go.
    for ck in "$run"checkpoints/epoch-*/; do
      [[ -f $ck/progress.json ]] || continue
      copy_small "$ck" "$out/checkpoints/$(basename "$ck")" progress.json metrics.csv
    done
    for old in "$out"/checkpoints/epoch-*/; do
      [[ -d $old && ! -d "$run"checkpoints/$(basename "$old") ]] && rm -rf "$old"
    done
  done
done

if [[ $commit == 1 ]]; then
  # Only docs/campaign/ goes into this commit, whatever else the work tree holds; a concurrent
  # git command of the foreground (index.lock) is waited for.
  for _ in $(seq 30); do
    if [[ ! -f .git/index.lock ]]; then
      git add -- "$dest" && break
    fi
    sleep 10
  done
  if ! git diff --cached --quiet -- "$dest"; then
    git commit -q -m "docs/campaign: snapshot of the campaign's runs ($(date -u +%Y-%m-%dT%H:%MZ))" \
      -- "$dest" && echo "campaign_snapshot: committed"
  fi
fi
exit $status

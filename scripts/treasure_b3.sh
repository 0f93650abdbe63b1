#!/usr/bin/env bash
# App. B.3: the adaptable policy trained with the treasure dynamics drawn uniformly (1/3), 60 %
# and 80 % of the time (10 seeds each, the rest of `maple treasure`'s defaults), and the table of
# docs/TREASURE.md ("Favouring the treasure dynamics in training") from their results.json.
#   scripts/treasure_b3.sh [ROOT]      (default runs/treasure-b3; M overrides the binary)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=${1:-runs/treasure-b3}
M=${M:-./target/release/maple}
for p in uniform 60 80; do
  if [[ ! -f $ROOT/$p/results.json ]]; then
    if [[ $p == uniform ]]; then extra=(); else extra=(--treasure-percent "$p"); fi
    "$M" --threads 1 treasure --out "$ROOT/$p" "${extra[@]}"
  fi
done
python3 - "$ROOT" <<'PY'
import json, sys
root = sys.argv[1]
print("| treasure share in training | greedy return, uniform deployment (mean ± std, 10 seeds) | ghost / nothing / treasure | seeds with the probe-reduce trajectories | first iteration with expected return ≥ 18.9 (median) | training return, last iteration (its own draw) |")
print("|---|---:|---:|---:|---:|---:|")
for p, name in [("uniform", "1/3 (uniform, App. B.2)"), ("60", "60 %"), ("80", "80 %")]:
    r = json.load(open(f"{root}/{p}/results.json"))["results"]
    seeds = r["per_seed"]
    per = [[t["j_adaptable"] for t in s["theorem1"]] for s in seeds]
    means = [sum(x) / 3 for x in per]
    m = sum(means) / len(means)
    sd = (sum((x - m) ** 2 for x in means) / len(means)) ** 0.5
    by_dyn = [sum(s[i] for s in per) / len(per) for i in range(3)]
    firsts = []
    for s in seeds:
        hit = [c["iteration"] for c in s["adaptable"]["curve"] if c["expected_return"] >= 18.9]
        firsts.append(hit[0] if hit else None)
    reached = sorted(x for x in firsts if x is not None)
    med = reached[len(reached) // 2] if reached else "–"
    probe = r["summary"]["seeds_matching_probe_reduce"]
    last = [s["adaptable"]["curve"][-1]["train_return"] for s in seeds]
    tr = sum(last) / len(last)
    probe_txt = f"{probe}/{len(seeds)}" if probe is not None else "–"
    print(f"| {name} | {m:.2f} ± {sd:.2f} | {by_dyn[0]:.1f} / {by_dyn[1]:.1f} / {by_dyn[2]:.1f} | {probe_txt} | {med} ({len(reached)}/{len(seeds)} seeds) | {tr:.2f} |")
PY

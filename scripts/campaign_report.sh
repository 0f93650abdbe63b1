#!/usr/bin/env bash
# The campaign's section of docs/RESULTS.md, regenerated from the committed small files of
# docs/campaign/<dataset>/ alone (no run directory, checkpoint or dataset file needed):
#
#   scripts/campaign_report.sh                 # every dataset in docs/campaign/
#   scripts/campaign_report.sh walker2d-medium-replay
#
# Per dataset: `maple report docs/campaign/<dataset> --out docs/img/campaign-<dataset>
# --section docs/RESULTS.md` (the table, a plain reading, diagnostics, the ensembles and the
# curves with the data dashed), with the official MAPLE repository's logged MAPLE-200 curve
# (docs/campaign/anchors/, D4RL walker2d-medium-expert: another dataset, labelled so) on the
# walker2d panels. Then README.md's headline (between its `<!-- BEGIN campaign headline -->`
# and `<!-- END campaign headline -->` lines): the first dataset's score table and curves, copied
# from its RESULTS.md section. Run scripts/campaign_snapshot.sh first to bring docs/campaign/ up
# to date.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=target/release/maple
if [[ ! -x $bin ]]; then
  scripts/setup_mujoco.sh > /dev/null
  cargo build --release --locked -p maple-cli
fi
if [[ $# -eq 0 ]]; then
  for d in docs/campaign/*/; do
    [[ -f $d/dataset.json || -n $(ls "$d"*/config.toml 2>/dev/null) ]] && set -- "$@" "$(basename "$d")"
  done
fi
anchor=docs/campaign/anchors/official-maple200-walker2d-medium-expert.csv
for ds in "$@"; do
  extra=()
  if [[ $ds == walker2d-* && -f $anchor ]]; then
    extra=(--anchor "$anchor" --anchor-label "official MAPLE-200 on D4RL walker2d-medium-expert (other data; 3 seeds)")
  fi
  "$bin" report "docs/campaign/$ds" --out "docs/img/campaign-$ds" --section docs/RESULTS.md \
    "${extra[@]}" > /dev/null
  echo "campaign_report: docs/RESULTS.md section campaign-$ds, figures in docs/img/campaign-$ds/"
done

# README.md's headline: the first dataset's table and figure, from its RESULTS.md section.
first=$1
begin="<!-- BEGIN maple report campaign-$first -->"
end="<!-- END maple report campaign-$first -->"
headline=$(awk -v b="$begin" -v e="$end" '
  $0 == b { inside = 1; next }
  $0 == e { inside = 0 }
  inside && /^\|/ && !done { print; table = 1; next }
  inside && table && !/^\|/ { done = 1 }
  inside && /^!\[learning curves\]\(img\// { sub(/\(img\//, "(docs/img/"); fig = $0 }
  END { print ""; print fig }' docs/RESULTS.md)
if grep -q '^<!-- BEGIN campaign headline -->$' README.md; then
  awk -v text="$headline" '
    /^<!-- BEGIN campaign headline -->$/ { print; print text; skip = 1; next }
    /^<!-- END campaign headline -->$/ { skip = 0 }
    !skip { print }' README.md > README.md.tmp && mv README.md.tmp README.md
  echo "campaign_report: README.md headline from campaign-$first"
fi

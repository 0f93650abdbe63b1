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
# walker2d panels. Run scripts/campaign_snapshot.sh first to bring docs/campaign/ up to date.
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
    extra=(--anchor "$anchor" --anchor-label "official MAPLE-200, D4RL walker2d-medium-expert (another dataset; mean of 3 logged seeds)")
  fi
  "$bin" report "docs/campaign/$ds" --out "docs/img/campaign-$ds" --section docs/RESULTS.md \
    "${extra[@]}" > /dev/null
  echo "campaign_report: docs/RESULTS.md section campaign-$ds, figures in docs/img/campaign-$ds/"
done

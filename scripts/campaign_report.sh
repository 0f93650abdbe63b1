#!/usr/bin/env bash
# The campaign's report for docs/RESULTS.md: `maple report` over each dataset's runs in
# $MAPLE_CAMPAIGN/runs/ (default $HOME/maple-campaign), into docs/campaign/<dataset>/
# (report.md with the score, data-level, paper and diagnostics tables; curves.png/svg).
#
#   scripts/campaign_report.sh                 # every dataset that has runs
#   scripts/campaign_report.sh walker2d-medium-replay
set -euo pipefail
cd "$(dirname "$0")/.."
root=${MAPLE_CAMPAIGN:-$PWD/campaign}
bin="$root/bin/campaign/maple"
[[ -x "$bin" ]] || bin="target/release/maple"
export MAPLE_MUJOCO_ASSETS="${MAPLE_MUJOCO_ASSETS:-$root/third_party/mujoco/assets}"
if [[ $# -eq 0 ]]; then
  set -- $(ls "$root/runs" 2>/dev/null)
fi
for ds in "$@"; do
  "$bin" report "$root/runs/$ds" --out "docs/campaign/$ds" > /dev/null
  echo "campaign_report: docs/campaign/$ds/report.md"
done

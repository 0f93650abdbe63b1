#!/usr/bin/env bash
# The Ctrl-C path of maple_rs.train under load: N rounds (default 200) of a child Python
# process training and receiving SIGINT — after its second epoch, or at a random moment of its
# life (start-up, import, data loading, training), alternately — each of which must exit within
# 60 s with KeyboardInterrupt and a stopped run with its checkpoint. While it runs, two
# CPU-bound processes load both cores (at normal priority), as a background job would.
#
#   scripts/stress_signals.sh [N]
set -euo pipefail
cd "$(dirname "$0")/.."
n=${1:-200}
burn() { while :; do :; done; }
burn & b1=$!
burn & b2=$!
trap 'kill $b1 $b2 2>/dev/null || true' EXIT
MAPLE_SIGNAL_STRESS=$n scripts/test_python.sh -s -k "ctrl_c"

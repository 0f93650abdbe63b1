#!/usr/bin/env bash
# The results campaign (docs/RESULTS.md "Campaign") in the background: two slots, one thread
# each, `nice 19`, each working through the same queue of resumable stages — run it in the first
# minutes of a session and it continues where the last one stopped (finished stages pass in
# seconds, killed runs resume from their checkpoints, a lost machine restarts from the shared
# inputs).
#
#   scripts/long_jobs.sh            # starts both slots; logs in campaign/logs/slot-{a,b}.log
#   scripts/long_jobs.sh status     # what each slot is doing
#   scripts/long_jobs.sh stop       # kills both slots and their maple processes (the
#                                   # checkpoints stay; start continues from them)
#
# Files: MAPLE_CAMPAIGN, default campaign/ in the work tree (ignored by git). Inputs: the first
# start copies ../shared/datasets/ into it (install.sh: the datasets and an unfinished ensemble
# fit, SHA-256 checked). The campaign binary is built from the work tree at the first start and
# then pinned (campaign/bin/campaign/, its commit in `revision`), so resumed runs continue with
# the code that started them.
#
# The queue, in order (scripts/campaign.sh does one stage; the two slots share out its cells
# through locks, so while one slot fits an ensemble the other trains the cells that do not need
# it). A stage marked `!` is a barrier: until all its cells are done, a slot does not go past it
# but comes back to the start of the queue. After every stage a slot copies the small files of
# every run to docs/campaign/ and commits that folder alone (scripts/campaign_snapshot.sh).
#   walker2d-medium-replay  MAPLE, MOPO × seeds 0-2 to epoch 20, 50, 100
#                           the comparison suite (TD3+BC, IQL, CQL, COMBO, MOBILE) × 3 to 20
#                           MOPO-loose, offline SAC × 3 to 100 !
#                           the comparison suite × 3 to 100 !
#                           MOPO, offline SAC × 3 to 1000 (the paper's budget)
#   halfcheetah-medium-replay, hopper-medium-replay: MAPLE, MOPO to 20, 50, 100 !
# Pause both slots for benchmarks with `kill -STOP` / `kill -CONT` on their processes.
set -euo pipefail
cd "$(dirname "$0")/.."
root=${MAPLE_CAMPAIGN:-$PWD/campaign}
export MAPLE_CAMPAIGN=$root
mkdir -p "$root/logs"
queue=(
  "20 walker2d-medium-replay maple mopo"
  "50 walker2d-medium-replay maple mopo"
  "100 walker2d-medium-replay maple mopo"
  "20 walker2d-medium-replay td3bc iql cql combo mobile"
  "100! walker2d-medium-replay mopo-loose sac-offline"
  "100! walker2d-medium-replay td3bc iql cql combo mobile"
  "1000 walker2d-medium-replay mopo sac-offline"
  "20 halfcheetah-medium-replay maple mopo"
  "50 halfcheetah-medium-replay maple mopo"
  "100! halfcheetah-medium-replay maple mopo"
  "20 hopper-medium-replay maple mopo"
  "50 hopper-medium-replay maple mopo"
  "100! hopper-medium-replay maple mopo"
)
case "${1:-start}" in
  status)
    for s in a b; do
      echo "slot $s: $(tail -n 1 "$root/logs/slot-$s.log" 2>/dev/null | tr '\r' '\n' | tail -n 1)"
    done
    pgrep -af "$root/bin/" || echo "no maple process of $root running"
    exit 0 ;;
  stop)
    # Each slot runs in its own session (setsid), so its whole tree — the step scripts, a
    # build, the maple process — is one process group.
    for s in a b; do
      if [[ -f "$root/logs/slot-$s.pid" ]]; then
        kill -TERM -- "-$(cat "$root/logs/slot-$s.pid")" 2>/dev/null || true
        rm -f "$root/logs/slot-$s.pid"
      fi
    done
    exit 0 ;;
  slot)
    while true; do
      pending=0
      for item in "${queue[@]}"; do
        read -r stage ds algos <<< "$item"
        barrier=0
        [[ $stage == *! ]] && { barrier=1; stage=${stage%!}; }
        rc=0
        ALGOS=$algos scripts/campaign.sh "$stage" "$ds" || rc=$?
        scripts/campaign_snapshot.sh --commit || echo "long_jobs: snapshot exit $?"
        if [[ $rc == 75 ]]; then
          pending=1
          # Another slot holds part of this stage: go on to later stages unless this one is a
          # barrier, in which case come back to the start of the queue after a pause.
          [[ $barrier == 1 ]] && break
        elif [[ $rc != 0 ]]; then
          echo "long_jobs: stage $stage of $ds ($algos) failed (exit $rc); going on"
        fi
      done
      [[ $pending == 0 ]] && break
      sleep 120
    done
    echo "long_jobs: slot $2: queue done ($(date -u +%H:%M:%S))"
    exit 0 ;;
  start)
    if [[ -x ../shared/datasets/install.sh ]]; then
      ../shared/datasets/install.sh >> "$root/logs/install.log" 2>&1 \
        || { echo "long_jobs: ../shared/datasets/install.sh failed (see $root/logs/install.log)" >&2; exit 1; }
    fi
    for s in a b; do
      if pgrep -f "scripts/long_jobs.sh slot $s" > /dev/null; then
        echo "slot $s is already running"
        continue
      fi
      setsid nohup nice -n 19 "$0" slot "$s" >> "$root/logs/slot-$s.log" 2>&1 < /dev/null &
      echo $! > "$root/logs/slot-$s.pid"
      echo "slot $s started (log $root/logs/slot-$s.log)"
      # The first slot builds and pins the binary; the second waits on its lock.
      sleep 2
    done ;;
  *) echo "usage: long_jobs.sh [start|status|stop]" >&2; exit 2 ;;
esac

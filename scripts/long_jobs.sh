#!/usr/bin/env bash
# Every long job of the results campaign (docs/DATASETS.md, docs/RESULTS.md) in two slots, one
# per core, each a fixed queue of resumable steps: run it at the start of a session and it
# continues where the last session stopped (finished steps are skipped in seconds, killed ones
# resume from their checkpoints).
#
#   scripts/long_jobs.sh            # starts both slots in the background, niced, logs in
#                                   # $MAPLE_CAMPAIGN/logs/slot-{a,b}.log
#   scripts/long_jobs.sh status     # what each slot is doing
#   scripts/long_jobs.sh stop       # kills both slots and their maple processes (the
#                                   # checkpoints stay; start continues from them)
#
# Slot a: walker2d data, then the walker2d-medium-replay campaign stage 100, walker2d-medium,
# halfcheetah-medium-replay, hopper-medium-replay. Slot b: halfcheetah data, hopper data, then the
# same campaign stages (the two copies share the cells through campaign.sh's locks) — but as
# soon as walker2d's medium-replay file exists, slot b pauses its collection for the
# walker2d-medium-replay stage (the issue's minimum cell) and resumes it after. Pause both slots
# for benchmarks with `kill -STOP` / `kill -CONT` on their processes.
set -euo pipefail
cd "$(dirname "$0")/.."
root=${MAPLE_CAMPAIGN:-$HOME/maple-campaign}
mkdir -p "$root/logs"
stage=${STAGE:-100}
datasets="walker2d-medium-replay walker2d-medium halfcheetah-medium-replay hopper-medium-replay"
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
    # A failed step is reported and the queue goes on (the campaign skips missing datasets).
    step() { "$@" || echo "long_jobs: '$*' failed (exit $?); going on"; }
    # yielding CMD...: runs CMD, but the campaign's critical path goes first: the moment
    # walker2d's medium-replay file exists (written when its SAC reaches the medium level, long
    # before slot a's 1M-step run ends) and the first campaign stage on it has not been done by
    # this slot, CMD is stopped (TERM; a collection resumes from its last checkpoint, at most
    # 25,000 steps back), that stage runs, and CMD starts again.
    first="walker2d-medium-replay"
    first_done="$root/logs/stage-$stage-$first.done"
    yielding() {
      while true; do
        setsid "$@" &
        local pid=$! preempted=0
        while kill -0 "$pid" 2>/dev/null; do
          if [[ ! -f $first_done && -f "$root/data/walker2d-expert.policies/medium-replay.hdf5" ]]; then
            echo "long_jobs: $first is ready; pausing '$*' for its stage $stage ($(date -u +%H:%M:%S))"
            kill -TERM -- "-$pid" 2>/dev/null || true
            preempted=1
            break
          fi
          sleep 60
        done
        local rc=0
        wait "$pid" || rc=$?
        if [[ $preempted == 1 ]]; then
          # Marked done even if a cell failed (campaign.sh reports it), so a broken cell cannot
          # make the slot stop and restart its collection every minute.
          scripts/campaign.sh "$stage" "$first" || true
          touch "$first_done"
          continue
        fi
        return "$rc"
      done
    }
    case $2 in
      a) step scripts/collect_d4rl.sh walker2d ;;
      b) step yielding scripts/collect_d4rl.sh halfcheetah
         step yielding scripts/collect_d4rl.sh hopper ;;
    esac
    # shellcheck disable=SC2086 # the dataset list is meant to split
    step scripts/campaign.sh "$stage" $datasets
    exit 0 ;;
  start)
    for s in a b; do
      if pgrep -f "scripts/long_jobs.sh slot $s" > /dev/null; then
        echo "slot $s is already running"
        continue
      fi
      setsid nohup nice -n 19 "$0" slot "$s" >> "$root/logs/slot-$s.log" 2>&1 < /dev/null &
      echo $! > "$root/logs/slot-$s.pid"
      echo "slot $s started (log $root/logs/slot-$s.log)"
    done ;;
  *) echo "usage: long_jobs.sh [start|status|stop]" >&2; exit 2 ;;
esac

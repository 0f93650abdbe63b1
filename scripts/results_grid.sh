# Reduced-budget comparison: MAPLE vs MOPO vs offline SAC, 3 seeds, own datasets.
# Usage: bash scripts/results_grid.sh DATASET...   (e.g. hopper-medium hopper-medium-replay)
# One 7-member ensemble per dataset (fitted once, dynamics seed 0, 20 epochs) shared by every
# run on that dataset; GRU 64 / [64, 64] networks (--reduced), 20 epochs x 250 updates, 5,000
# rollouts per epoch into a 50,000-window pool, 5 full-length evaluation episodes per epoch.
# Run from the repository root after `cargo build --release -p maple-cli`; M overrides the binary.
# Budget overrides (defaults = the grid of docs/RESULTS.md): ROOT (runs/res), EPOCHS (20),
# UPDATES per epoch (250), THREADS (all). A fitted ensemble is taken from
# $ROOT/<dataset>/dynamics, else from runs/res/<dataset>/dynamics.
set -u
M=${M:-./target/release/maple}
ROOT=${ROOT:-runs/res}
EPOCHS=${EPOCHS:-20}
UPDATES=${UPDATES:-250}
THREADS=${THREADS:+--threads $THREADS}
for seed in 0 1 2; do
  for d in "$@"; do
    task=${d%%-*}
    for algo in maple mopo sac-offline; do
      out=$ROOT/$d/$algo-s$seed
      dyn=$ROOT/$d/dynamics; [ -d $dyn ] || dyn=runs/res/$d/dynamics
      [ -f $out/done ] && continue
      rm -rf $out; mkdir -p $out
      [ $algo != sac-offline ] && cp -r $dyn $out/dynamics
      start=$(date +%s)
      if $M $THREADS train --algo $algo --dataset runs/data/$d-v2.hdf5 --env $task --models 7 \
          --dynamics-seed 0 --dynamics-max-epochs 20 --seed $seed --reduced --epochs $EPOCHS --updates $UPDATES \
          --rollout-batch 5000 --eval-episodes 5 --set eval_max_steps=1000 --set model_pool_rows=50000 \
          --out $out --quiet > $out/stdout.txt 2> $out/stderr.txt; then
        echo "$d $algo s$seed $(( $(date +%s) - start )) s: $(tail -1 $out/stdout.txt)"; touch $out/done
      else
        echo "$d $algo s$seed FAILED: $(tail -3 $out/stderr.txt)"
      fi
    done
  done
done

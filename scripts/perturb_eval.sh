# Evaluates every finished run under ROOT (default runs/sweeps/reduced_grid_x4, the runs of
# sweeps/reduced_grid_x4.toml; run directories one or two levels down) in the nominal task and under
# perturbed dynamics (`maple eval --perturb`), 10 episodes each, then `maple report` with its
# perturbed-dynamics table. Usage: bash scripts/perturb_eval.sh [ROOT] [SCALES...]
# (default scales: mass=0.7 mass=1.3 friction=0.5 gravity=1.3). M overrides the binary.
# Runs already evaluated (marked `evaluated`) are skipped.
set -u
M=${M:-./target/release/maple}
ROOT=${1:-runs/sweeps/reduced_grid_x4}
shift || true
SCALES=${*:-mass=0.7 mass=1.3 friction=0.5 gravity=1.3}
for cfg in $ROOT/*/config.toml $ROOT/*/*/config.toml; do
  [ -f "$cfg" ] || continue
  run=$(dirname "$cfg")
  grep -q '"status": "finished"' $run/meta.json 2>/dev/null || continue
  [ -f $run/evaluated ] && continue
  $M eval $run --episodes 10 > /dev/null || echo "eval failed: $run"
  for p in $SCALES; do
    $M eval $run --episodes 10 --perturb $p > /dev/null || echo "eval --perturb $p failed: $run"
  done
  touch $run/evaluated; echo "evaluated $run"
done
$M report $ROOT --out $ROOT/report

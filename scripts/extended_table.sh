#!/usr/bin/env bash
# The extended-suite table (docs/results.md, "The extended suite"): every detector kind, raw and
# referenced, evaluated on `build-benchmark --suite extended`. Resumable: rerun after an
# interruption, each step skips what is done.
#
#   scripts/extended_table.sh [step]   step: all (default) | data | train | reference | eval
#
# It needs the demonstrations of scripts/full_run.sh (`demos`, `calib`) and trains the shared RC-NF,
# FailDetect, Mahalanobis and kNN as that script does (`train`, `baselines`). The per-task RC-NF of
# scripts/per_task_longer.sh (the best recipe) joins the table when its run folder exists.
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1
DEMOS=data/libero10_demos.h5
EXT=data/libero_anomaly10_extended.h5
OUT=${OUT:-runs/eval_extended}
WORKERS=${WORKERS:-2}
BEST=${BEST:-runs/rcnf_per_task_val9}   # scripts/per_task_longer.sh's validation choice
step=${1:-all}
run() { [[ $step == all || $step == "$1" ]]; }

if run data; then
  scripts/full_run.sh demos
  scripts/full_run.sh calib
  [[ -f $EXT ]] || rcnf-gym build-benchmark --suite extended --episodes 10 --workers "$WORKERS" --out "$EXT"
fi
if run train; then
  scripts/full_run.sh train
  scripts/full_run.sh baselines
fi
detectors=(runs/rcnf runs/faildetect runs/mahalanobis runs/knn)
[[ -f $BEST/model.pt ]] && detectors=("$BEST" "${detectors[@]}")
if run reference; then
  for d in "${detectors[@]}"; do
    [[ -f ${d}_ref/model.pt ]] || rcnf-gym reference --detector "$d" --data "$DEMOS" --out "${d}_ref"
  done
fi
if run eval; then
  all=()
  for d in "${detectors[@]}"; do all+=("$d" "${d}_ref"); done
  rcnf-gym evaluate --benchmark "$EXT" --detectors "${all[@]}" --out "$OUT" --workers "$WORKERS"
  echo "tables: $OUT/results.md"
fi

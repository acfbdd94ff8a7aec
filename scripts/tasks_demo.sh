#!/usr/bin/env bash
# One shared RC-NF against one RC-NF per task, on all ten LIBERO-10 tasks at the demo's sizes
# (8 train / 2 val / 3 + 3 calibration demonstrations a task, 8 epochs at stride 1, the demo's
# benchmark slice of every task: 2 episodes per anomaly and compartment, as many normal ones).
# Both sides see the same windows the same number of times; the per-task models are combined with
# `rcnf-gym combine` and evaluated beside the shared one and the sanity baselines. About 50 min on
# 2 cores. Resumable: every step skips what is done.
#   scripts/tasks_demo.sh
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1
OUT=${OUT:-runs/tasks_demo}
EPOCHS=${EPOCHS:-8}
WORKERS=${WORKERS:-2}
mkdir -p "$OUT"
rcnf-gym collect --tasks all --splits train --episodes 8 --workers "$WORKERS" --out "$OUT/demos.h5"
rcnf-gym collect --tasks all --splits val --episodes 2 --workers "$WORKERS" --out "$OUT/demos.h5"
rcnf-gym collect --tasks all --splits calib1,calib2 --episodes 6 --workers "$WORKERS" --out "$OUT/demos.h5"
rcnf-gym build-benchmark --tasks all --episodes 2 --workers "$WORKERS" --out "$OUT/benchmark.h5"
train() {  # out, tasks, extra args
  [[ -f $1/model.pt ]] || rcnf-gym train --data "$OUT/demos.h5" --tasks "$2" --out "$1" \
      --epochs "$EPOCHS" --resume --no-progress "${@:3}"
}
train "$OUT/rcnf_shared" all &        # lane 1: the shared model
for k in 0 1 2 3 4 5 6 7 8 9; do      # lane 2: one model per task, then the combination
  train "$OUT/per_task/task$k" "$k"
done
wait
rcnf-gym combine --detectors "$OUT"/per_task/task{0..9} --out "$OUT/rcnf_per_task"
for k in mahalanobis knn; do
  [[ -f $OUT/$k/model.pt ]] || rcnf-gym train-baseline --kind "$k" --data "$OUT/demos.h5" --tasks all --out "$OUT/$k"
done
rcnf-gym evaluate --benchmark "$OUT/benchmark.h5" --out "$OUT/eval" \
    --detectors "$OUT/rcnf_shared" "$OUT/rcnf_per_task" "$OUT/mahalanobis" "$OUT/knn"

#!/usr/bin/env bash
# One shared RC-NF against one RC-NF per task, on all ten LIBERO-10 tasks at the demo's sizes
# (8 train / 2 val / 3 + 3 calibration demonstrations a task; the demo's benchmark slice of every
# task: 2 episodes per anomaly and compartment, as many normal ones). At 8 epochs (stride 1) the
# shared model and the ten per-task models see every window equally often; at 64 epochs the ten
# per-task models, and one model shared by tasks 0, 4 and 5. Per-task models are combined with
# `rcnf-gym combine` and evaluated beside the shared ones and the sanity baselines (docs/experiments/
# shared-vs-per-task.md). Data about 25 min, the 8-epoch models 15 min, the 64-epoch ones
# about 80 min, on 2 cores (two training lanes of one torch thread each). Resumable: every step
# skips what is done.
#   scripts/tasks_demo.sh
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1
OUT=${OUT:-runs/tasks_demo}
EPOCHS=${EPOCHS:-8}
LONG_EPOCHS=${LONG_EPOCHS:-64}
WORKERS=${WORKERS:-2}
mkdir -p "$OUT"
rcnf-gym collect --tasks all --split train --episodes 8 --workers "$WORKERS" --out "$OUT/demos.h5"
rcnf-gym collect --tasks all --split val --episodes 2 --workers "$WORKERS" --out "$OUT/demos.h5"
rcnf-gym collect --tasks all --split calib1,calib2 --episodes 6 --workers "$WORKERS" --out "$OUT/demos.h5"
rcnf-gym build-benchmark --tasks all --episodes 2 --workers "$WORKERS" --out "$OUT/benchmark.h5"
train() {  # out, tasks, epochs
  [[ -f $1/model.pt ]] || rcnf-gym train --data "$OUT/demos.h5" --tasks "$2" --out "$1" \
      --epochs "$3" --resume --no-progress
}
(  # lane 1: the shared models, then half of the long per-task ones
  train "$OUT/rcnf_shared" all "$EPOCHS"
  train "$OUT/shared3_long" 0,4,5 "$LONG_EPOCHS"
  for k in 9 8 7; do train "$OUT/per_task_long/task$k" "$k" "$LONG_EPOCHS"; done
) &
for k in 0 1 2 3 4 5 6 7 8 9; do train "$OUT/per_task/task$k" "$k" "$EPOCHS"; done  # lane 2
for k in 0 1 2 3 4 5 6; do train "$OUT/per_task_long/task$k" "$k" "$LONG_EPOCHS"; done
wait
rcnf-gym combine --detectors "$OUT"/per_task/task{0..9} --out "$OUT/rcnf_per_task"
rcnf-gym combine --detectors "$OUT"/per_task_long/task{0..9} --out "$OUT/rcnf_per_task_long"
# tasks 0, 4, 5 from the shared long model, the others from the 8-epoch per-task models
rcnf-gym combine --detectors "$OUT/shared3_long" "$OUT"/per_task/task{1,2,3,6,7,8,9} --out "$OUT/rcnf_shared3_long"
for k in mahalanobis knn; do
  [[ -f $OUT/$k/model.pt ]] || rcnf-gym train --kind "$k" --data "$OUT/demos.h5" --tasks all --out "$OUT/$k"
done
rcnf-gym evaluate --benchmark "$OUT/benchmark.h5" --out "$OUT/eval" --detectors "$OUT/rcnf_shared" \
    "$OUT/rcnf_per_task" "$OUT/rcnf_shared3_long" "$OUT/rcnf_per_task_long" "$OUT/mahalanobis" "$OUT/knn"
python scripts/plot_per_task.py --results "$OUT/eval/results.json" --out "$OUT/eval/per_task_auc.png"

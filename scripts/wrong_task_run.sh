#!/usr/bin/env bash
# The paper's supplementary experiment (Role of Task Embedding) on wrong-task rollouts, full data:
# the book task's scene and instruction with a variant task's own expert driving (front, left or
# right compartment; `build-benchmark --wrong-task`), `t_anomaly` where its actions part from the
# back-compartment expert's. Models trained on the book task and its three variants (tasks 5,10,11,12)
# as tasks of their own: RC-NF with and without the task embedding, and FailDetect. Without the
# task embedding, a front-compartment trajectory is normal for the model. Evaluated beside the
# per-task RC-NF (book member) and the sanity baselines.
#
#   scripts/wrong_task_run.sh          resumable: every step skips what is done
#
# Times on a shared 2-core CPU (with other jobs running): the rollouts 4 min (60
# episodes, 1 worker), the demonstrations 12 min (200 episodes, 1 worker), each RC-NF about 35 min.
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1
WRONG=data/libero_wrong_task.h5
DEMOS=data/libero_book_variants_demos.h5  # 50 episodes each of tasks 5, 10, 11, 12 (all init states)
OUT=runs/wrong_task
WORKERS=${WORKERS:-1}
STRIDE=${STRIDE:-6}
EPOCHS=${EPOCHS:-24}
HIDDEN=${HIDDEN:-64}
FD_STRIDE=${FD_STRIDE:-4}
FD_EPOCHS=${FD_EPOCHS:-10}
DEVICE=${DEVICE:-cpu}
TASKS=5,10,11,12

rcnf-gym build-benchmark --wrong-task --episodes 10 --workers "$WORKERS" --out "$WRONG"
rcnf-gym collect --tasks "$TASKS" --episodes 50 --workers "$WORKERS" --out "$DEMOS"
train() {  # name, extra args
  [[ -f $OUT/$1/model.pt ]] || rcnf-gym train --data "$DEMOS" --tasks "$TASKS" --out "$OUT/$1" --stride "$STRIDE" \
      --epochs "$EPOCHS" --hidden "$HIDDEN" --device "$DEVICE" --resume --no-progress "${@:2}"
}
train rcnf_variants &
train rcnf_no_te_variants --ablation no_task_embedding
wait
[[ -f $OUT/faildetect_variants/model.pt ]] || rcnf-gym train --kind faildetect --data "$DEMOS" \
    --tasks "$TASKS" --out "$OUT/faildetect_variants" --stride "$FD_STRIDE" --epochs "$FD_EPOCHS" \
    --device "$DEVICE" --no-progress
rcnf-gym calibrate --detector "$OUT/faildetect_variants/model.pt" --data "$DEMOS"
extra=()
for d in runs/rcnf_per_task_h64 runs/mahalanobis runs/knn; do [[ -f $d/model.pt ]] && extra+=("$d"); done
rcnf-gym evaluate --benchmark "$WRONG" --out "$OUT/eval" --workers "$WORKERS" --detectors \
    "$OUT/rcnf_variants" "$OUT/rcnf_no_te_variants" "$OUT/faildetect_variants" "${extra[@]}"

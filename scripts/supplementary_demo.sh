#!/usr/bin/env bash
# The paper's supplementary experiment (Role of Task Embedding), at demo scale, after `rcnf-gym demo`:
# the three wrong-compartment book tasks (10-12: left, front, right) join the training set as tasks
# of their own, so Spatial Misalignment becomes a task-specific anomaly (an in-domain trajectory
# under the wrong instruction). Trains RC-NF, RC-NF without task embedding and FailDetect on the book
# task alone and on book + variants, all with the demo's sizes, and evaluates them on the demo's
# benchmark slice (runs/demo/benchmark.h5). Resumable: every step skips what is done.
#   rcnf-gym demo --out runs/demo && scripts/supplementary_demo.sh
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1
DEMO=runs/demo
OUT=runs/supplementary
EPOCHS=${EPOCHS:-8}
FD_EPOCHS=${FD_EPOCHS:-20}
[[ -f $DEMO/demos.h5 && -f $DEMO/benchmark.h5 ]] || { echo "run 'rcnf-gym demo --out $DEMO' first" >&2; exit 1; }
mkdir -p "$OUT"
if [[ ! -f $OUT/demos.h5 ]]; then  # the demo's 16 book demonstrations, plus as many of each variant
  cp "$DEMO/demos.h5" "$OUT/demos.tmp.h5" && mv "$OUT/demos.tmp.h5" "$OUT/demos.h5"
fi
rcnf-gym collect --tasks 10,11,12 --split train --episodes 8 --out "$OUT/demos.h5"
rcnf-gym collect --tasks 10,11,12 --split val --episodes 2 --out "$OUT/demos.h5"
rcnf-gym collect --tasks 10,11,12 --split calib1,calib2 --episodes 6 --out "$OUT/demos.h5"
train() {  # name, tasks, extra args
  [[ -f $OUT/$1/model.pt ]] || rcnf-gym train --data "$OUT/demos.h5" --tasks "$2" --out "$OUT/$1" \
      --epochs "$EPOCHS" --resume --no-progress "${@:3}"
}
train rcnf_book 5 &
train rcnf_variants 5,10,11,12
wait
train rcnf_no_te_book 5 --ablation no_task_embedding &
train rcnf_no_te_variants 5,10,11,12 --ablation no_task_embedding
wait
for t in book:5 variants:5,10,11,12; do
  [[ -f $OUT/faildetect_${t%%:*}/model.pt ]] || rcnf-gym train --kind faildetect --data "$OUT/demos.h5" \
      --tasks "${t#*:}" --out "$OUT/faildetect_${t%%:*}" --epochs "$FD_EPOCHS" --no-progress &
done
wait
rcnf-gym evaluate --benchmark "$DEMO/benchmark.h5" --out "$OUT/eval" --detectors \
    "$OUT/rcnf_book" "$OUT/rcnf_variants" "$OUT/rcnf_no_te_book" "$OUT/rcnf_no_te_variants" \
    "$OUT/faildetect_book" "$OUT/faildetect_variants"

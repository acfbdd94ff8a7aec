#!/usr/bin/env bash
# The per-task RC-NFs trained longer (96 epochs), evaluated on validation and
# test, then width 128 on the tasks validation favoured before (2, 4, 7), chosen per task on
# validation only, and that choice evaluated on test. Needs scripts/full_run.sh's demos, calib,
# val_benchmark and benchmark. Every step is resumable and skips what is done: rerun it after an
# interruption.
#
#   scripts/per_task_longer.sh            # about 5 h at width 64, then 5 h at width 128 (2 cores)
#   PT_LANES="9 7,8" scripts/per_task_longer.sh   # the width-64 lanes balanced over the tasks left
#
# Outputs: runs/rcnf_per_task_e96 (width 64, 96 epochs), runs/rcnf_per_task_e96_h128 (tasks 2, 4, 7
# at width 128), runs/rcnf_per_task_e96_h128_on_2_4_7 (those three swapped in), runs/val_eval12 and
# runs/eval12 (results.json, results.md), runs/rcnf_per_task_val12 (the validation choice), and each
# RUN_ref beside its RUN: the score relative to similar robot states (`rcnf-gym reference`).
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1
DEMOS=data/libero10_demos.h5
BENCH=data/libero_anomaly10.h5
VAL_BENCH=data/libero_anomaly10_val.h5
E96=runs/rcnf_per_task_e96
H128=runs/rcnf_per_task_e96_h128
MIX=runs/rcnf_per_task_e96_h128_on_2_4_7
CHOSEN=runs/rcnf_per_task_val12
WIDE_TASKS=${WIDE_TASKS:-"2 4,7"}   # one lane (one core) each

say() { echo "== $* $(date)"; }
evaluate() {  # evaluate BENCHMARK OUT DETECTOR...: skipped when OUT's results have every detector
  # (a rerun with more detectors reuses the scores cached in OUT/scores)
  local bench=$1 out=$2; shift 2
  if [[ -f $out/results.json ]] && python - "$out/results.json" "$@" <<'EOF'
import json, sys
from pathlib import Path
scored = json.loads(Path(sys.argv[1]).read_text())  # keyed by each detector's run directory name
sys.exit(0 if all(Path(d).name in scored for d in sys.argv[2:]) else 1)
EOF
  then return; fi
  rcnf-gym evaluate --benchmark "$bench" --detectors "$@" --out "$out" --workers 2
}

say "width 64, 96 epochs"
[[ -f $E96/model.pt ]] || PT_EPOCHS=96 PT_HIDDEN=64 PT_OUT=$E96 scripts/full_run.sh per_task

say "baselines"
for k in mahalanobis knn; do
  [[ -f runs/$k/model.pt ]] || rcnf-gym train --kind "$k" --data "$DEMOS" --tasks all --out "runs/$k"
done

say "scores relative to similar robot states (rcnf-gym reference)"
reference() { [[ -f ${1}_ref/model.pt ]] || rcnf-gym reference --detector "$1" --data "$DEMOS" --out "${1}_ref"; }
for run in runs/mahalanobis runs/knn "$E96"; do reference "$run"; done
REFS=(runs/mahalanobis_ref runs/knn_ref)

say "validation and test, width 64"
evaluate "$VAL_BENCH" runs/val_eval12 "$E96" "${E96}_ref" runs/mahalanobis runs/knn "${REFS[@]}"
evaluate "$BENCH" runs/eval12 "$E96" "${E96}_ref" runs/mahalanobis runs/knn "${REFS[@]}"

say "width 128 on tasks $WIDE_TASKS"
train_wide() {
  rcnf-gym train --per-task --data "$DEMOS" --tasks "$1" --out "$H128" --stride 3 --epochs 96 \
      --hidden 128 --resume --no-progress
}
read -ra lanes <<< "$WIDE_TASKS"
pids=()
for i in "${!lanes[@]}"; do
  train_wide "${lanes[i]}" > "${H128}_lane$((i + 1)).log" 2>&1 & pids+=($!)
done
for pid in "${pids[@]}"; do wait "$pid"; done

say "the mix: width 128 where trained, width 64 elsewhere"
if [[ ! -f $MIX/model.pt ]]; then
  mkdir -p "$MIX/tasks"
  for member in "$E96"/tasks/*; do
    task=$(basename "$member")
    src=$member
    [[ -f $H128/tasks/$task/model.pt ]] && src=$H128/tasks/$task
    ln -sfn "$(realpath "$src")" "$MIX/tasks/$task"
  done
  rcnf-gym combine --detectors "$MIX"/tasks/* --out "$MIX"
fi

say "validation: the mix, then the choice per task"
evaluate "$VAL_BENCH" runs/val_eval12 "$E96" "$MIX" runs/mahalanobis runs/knn
[[ -f $CHOSEN/model.pt ]] || python scripts/choose_per_task.py --results runs/val_eval12/results.json \
    --candidates "$E96" "$MIX" --out "$CHOSEN"

say "test: the validation choice, raw and referenced"
reference "$CHOSEN"
evaluate "$BENCH" runs/eval12 "$E96" "${E96}_ref" "$CHOSEN" "${CHOSEN}_ref" runs/mahalanobis runs/knn "${REFS[@]}"
say "done"

#!/usr/bin/env bash
# The Fetch family end to end: demonstrations, the FetchAnomaly benchmark, RC-NF (the paper's
# schedule: 100 epochs, stride 1), its four ablations, FailDetect and the sanity baselines, and the
# evaluation table (runs/fetch/eval). Resumable: every step skips what is already there.
#   scripts/fetch_run.sh            # everything
#   scripts/fetch_run.sh train      # one lane: demos | benchmark | train | ablations | baselines | eval
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1
DEMOS=data/fetch_demos.h5
BENCH=data/fetch_anomaly.h5
RUNS=runs/fetch
WORKERS=${WORKERS:-1}
EPOCHS=${EPOCHS:-100}
ABL_EPOCHS=${ABL_EPOCHS:-20}
ABL_STRIDE=${ABL_STRIDE:-2}
FD_EPOCHS=${FD_EPOCHS:-20}
DEVICE=${DEVICE:-cpu}
lane=${1:-all}
run() { [[ $lane == all || $lane == "$1" ]]; }
if run demos; then      # 3 passes over the 50 layouts (90 train, 12 val episodes), then 30 + 30 calibration
  rcnf-gym collect --tasks fetch --episodes 150 --workers "$WORKERS" --out "$DEMOS"
  rcnf-gym collect --tasks fetch --split calib1,calib2 --episodes 60 --workers "$WORKERS" --out "$DEMOS"
fi
if run benchmark; then  # Gripper Open, Slippage, Misplace and normal episodes on the test layouts 40-49
  rcnf-gym build-benchmark --tasks fetch --episodes 10 --workers "$WORKERS" --out "$BENCH"
fi
if run train; then      # calibrates on calib1/calib2 at the end
  [[ -f $RUNS/rcnf/model.pt ]] || rcnf-gym train --data "$DEMOS" --out "$RUNS/rcnf" \
      --epochs "$EPOCHS" --stride 1 --device "$DEVICE" --resume --no-progress
fi
if run baselines; then
  [[ -f $RUNS/faildetect/model.pt ]] || rcnf-gym train --kind faildetect --data "$DEMOS" \
      --out "$RUNS/faildetect" --epochs "$FD_EPOCHS" --device "$DEVICE" --no-progress
  rcnf-gym calibrate --detector "$RUNS/faildetect/model.pt" --data "$DEMOS"
  for k in mahalanobis knn; do
    [[ -f $RUNS/$k/model.pt ]] || rcnf-gym train --kind "$k" --data "$DEMOS" --out "$RUNS/$k"
  done
fi
if run ablations; then  # the four ablations, and the full model on the same (shorter) schedule beside them
  for ab in full no_task_embedding no_robot_state no_positional_branch no_shape_branch; do
    [[ -f $RUNS/rcnf_$ab/model.pt ]] || rcnf-gym train --data "$DEMOS" --out "$RUNS/rcnf_$ab" \
        --ablation "$ab" --stride "$ABL_STRIDE" --epochs "$ABL_EPOCHS" --device "$DEVICE" --resume --no-progress
  done
fi
if run eval; then
  rcnf-gym evaluate --benchmark "$BENCH" --out "$RUNS/eval" \
      --detectors "$RUNS/rcnf" "$RUNS/faildetect" "$RUNS/mahalanobis" "$RUNS/knn" \
      "$RUNS/rcnf_full" "$RUNS/rcnf_no_task_embedding" "$RUNS/rcnf_no_robot_state" \
      "$RUNS/rcnf_no_positional_branch" "$RUNS/rcnf_no_shape_branch"
fi

#!/usr/bin/env bash
# The full-size runs behind docs/results.md's tables, on CPU, in the order they depend on each other.
# Every step is resumable (rerun the script after an interruption) and skips what is done.
#
#   scripts/full_run.sh [lane]     lane: all (default) | demos | benchmark | val_benchmark | calib |
#                                  variants | train | ablations | baselines | eval | per_task (not in
#                                  all: one RC-NF per task at PT_EPOCHS and PT_HIDDEN into PT_OUT, two
#                                  lanes of five tasks; eval picks up runs/rcnf_per_task[_h64] if
#                                  they exist)
#
# Times on a 2-core CPU machine (up to 2x longer when other jobs share it): demos 18-40 min,
# benchmark 18-50, val_benchmark 10, calibration extras 5-10, RC-NF ~40, ablations ~20, baselines
# ~15, evaluation ~20; per_task about 64 min at width 32 and 2 h at width 64 (two lanes).
# `benchmark`/`calib`/`baselines` and `train`/`ablations` can run as two parallel lanes. Training
# runs on one torch thread (OMP_NUM_THREADS=1): on a shared 2-core machine two threads were
# measured up to 20x slower. With a GPU, pass DEVICE=cuda and the paper's schedule (STRIDE=1 EPOCHS=100).
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1
DEMOS=data/libero10_demos.h5
BENCH=data/libero_anomaly10.h5
VAL_BENCH=data/libero_anomaly10_val.h5   # the same anomalies on the validation init states: for tuning
WORKERS=${WORKERS:-2}
STRIDE=${STRIDE:-3}          # training windows every 3rd frame (CPU budget; the default is 1)
EPOCHS=${EPOCHS:-16}         # the default is 100; 16 is the CPU budget of docs/results.md
ABL_STRIDE=${ABL_STRIDE:-8}
ABL_EPOCHS=${ABL_EPOCHS:-6}
FD_STRIDE=${FD_STRIDE:-4}
FD_EPOCHS=${FD_EPOCHS:-10}
PT_EPOCHS=${PT_EPOCHS:-64}   # per-task models: 64 epochs took RC-NF to 0.915 / 0.852 at demo scale
PT_HIDDEN=${PT_HIDDEN:-64}   # per-task RCPQNet width, chosen on VAL_BENCH (32: the width-32 row)
PT_OUT=${PT_OUT:-runs/rcnf_per_task_h64}
PT_LANES=${PT_LANES:-"0,2,4,6,8 1,3,5,7,9"}  # one training process (one core) per lane
DEVICE=${DEVICE:-cpu}
lane=${1:-all}

run() { [[ $lane == all || $lane == "$1" ]]; }

if run demos; then      # 50 episodes a task (init states 0-49)
  rcnf-gym collect --tasks all --episodes 50 --workers "$WORKERS" --out "$DEMOS"
fi
if run benchmark; then  # LIBERO-Anomaly-10 on the held-out init states 40-49
  rcnf-gym build-benchmark --episodes 10 --workers "$WORKERS" --out "$BENCH"
fi
if run val_benchmark; then  # 6 episodes per task and anomaly on the validation init states 30-33 (10 min)
  rcnf-gym build-benchmark --split val --episodes 6 --workers "$WORKERS" --out "$VAL_BENCH"
fi
if run calib; then      # 3 passes over the calibration init states: 9 episodes per split and task
  rcnf-gym collect --tasks all --split calib1,calib2 --episodes 18 --workers "$WORKERS" --out "$DEMOS"
fi
if run variants; then   # the paper's supplementary set: the three wrong-compartment book tasks
  rcnf-gym collect --tasks 10,11,12 --episodes 50 --workers "$WORKERS" --out "$DEMOS"
fi
if run train; then
  [[ -f runs/rcnf/model.pt ]] || rcnf-gym train --data "$DEMOS" --tasks all --out runs/rcnf \
      --stride "$STRIDE" --epochs "$EPOCHS" --device "$DEVICE" --resume --no-progress
  rcnf-gym calibrate --detector runs/rcnf/model.pt --data "$DEMOS"
fi
if run ablations; then
  for ab in no_task_embedding no_robot_state no_positional_branch no_shape_branch; do
    [[ -f runs/rcnf_$ab/model.pt ]] || rcnf-gym train --data "$DEMOS" --tasks all --out "runs/rcnf_$ab" \
        --ablation "$ab" --stride "$ABL_STRIDE" --epochs "$ABL_EPOCHS" --device "$DEVICE" --resume \
        --no-progress   # calibrates at the end (evaluate needs thresholds)
  done
fi
if run baselines; then
  [[ -f runs/faildetect/model.pt ]] || rcnf-gym train --kind faildetect --data "$DEMOS" --tasks all \
      --out runs/faildetect --stride "$FD_STRIDE" --epochs "$FD_EPOCHS" --device "$DEVICE" --no-progress
  rcnf-gym calibrate --detector runs/faildetect/model.pt --data "$DEMOS"
  for k in mahalanobis knn; do
    [[ -f runs/$k/model.pt ]] || rcnf-gym train --kind "$k" --data "$DEMOS" --tasks all --out "runs/$k"
  done
fi
if [[ $lane == per_task ]]; then  # two lanes of five tasks (one core each), then one checkpoint
  per_task() {
    rcnf-gym train --per-task --data "$DEMOS" --tasks "$1" --out "$PT_OUT" --stride "$STRIDE" \
        --epochs "$PT_EPOCHS" --hidden "$PT_HIDDEN" --device "$DEVICE" --resume --no-progress
  }
  read -ra lanes <<< "$PT_LANES"
  pids=()
  for i in "${!lanes[@]}"; do
    if (( i + 1 < ${#lanes[@]} )); then
      per_task "${lanes[i]}" > "${PT_OUT}_lane$((i + 1)).log" 2>&1 & pids+=($!)
    else
      per_task "${lanes[i]}"   # the last lane in the foreground
    fi
  done
  for pid in "${pids[@]}"; do wait "$pid"; done
  per_task all  # every task is trained by now: this joins them into $PT_OUT/model.pt
fi
if run eval; then
  extra=()
  for d in runs/rcnf_per_task runs/rcnf_per_task_h64; do [[ -f $d/model.pt ]] && extra+=("$d"); done
  rcnf-gym evaluate --benchmark "$BENCH" --out runs/eval \
      --detectors runs/rcnf "${extra[@]}" runs/faildetect runs/mahalanobis runs/knn \
      runs/rcnf_no_task_embedding runs/rcnf_no_robot_state runs/rcnf_no_positional_branch runs/rcnf_no_shape_branch
fi

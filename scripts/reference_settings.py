"""Choose ``rcnf-gym reference``'s k and reach on the validation benchmark: one table row per setting.

    python scripts/reference_settings.py --model runs/knn --data data/libero10_demos.h5 \
        --val runs/val_eval12 data/libero_anomaly10_val.h5 --k 1 5 20 --reach none 0.5 0.9 0.99

For each (k, reach) builds the reference and thresholds with ``StateReferencedDetector.calibrate``
(the base detector scores the calibration windows again for each setting) and prints the pooled AUC / AP
of ``evaluate``'s ``summarize`` on the validation episodes (the base's per-frame scores are read from
``evaluate``'s cache in EVAL_DIR: run ``rcnf-gym evaluate --benchmark BENCH --detectors MODEL --out
EVAL_DIR`` first), with the per-episode TPR / TNR at the calibrated thresholds. Validation only: the
test benchmark is for the chosen setting.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from rcnf_gym.data.episodes import iter_episodes
from rcnf_gym.detectors import load
from rcnf_gym.detectors.state_reference import StateReferencedDetector, state_features
from rcnf_gym.detectors.training import CalibrationOptions, open_splits
from rcnf_gym.eval.evaluate import cached_scores, checkpoint_path
from rcnf_gym.eval.metrics import summarize
from rcnf_gym.eval.offline import score_benchmark
from rcnf_gym.monitoring import padded_windows


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--model", required=True, help="the base detector's run directory")
    parser.add_argument("--data", type=Path, required=True, help="demonstrations (calib1, calib2)")
    parser.add_argument("--val", nargs=2, metavar=("EVAL_DIR", "BENCHMARK"), required=True)
    parser.add_argument("--k", type=int, nargs="+", default=[5])
    parser.add_argument("--reach", nargs="+", default=["0.9"], help="quantiles, or 'none'")
    args = parser.parse_args()
    base = load(checkpoint_path(args.model))
    det = StateReferencedDetector(base)
    splits = open_splits(args.data, det.window, 1, getattr(base, "tasks", None), pad_start=True)
    eval_dir, bench = args.val
    episodes = list(score_benchmark(base, bench, cached=cached_scores(args.model, bench, eval_dir)))
    features = {
        name: state_features(padded_windows(np.asarray(ep["robot_state"], np.float32), det.window))
        for name, ep in iter_episodes(bench)
    }

    def row(label: str, result: dict) -> None:
        cells = "  ".join(f"{kind} {m['auc']:.3f}/{m['ap']:.3f}" for kind, m in result.items())
        print(
            f"{args.model} {label}: {cells}  tpr {result['average']['tpr']:.3f} tnr {result['average']['tnr']:.3f}"
        )

    row("raw", summarize(episodes, det.window - 1))
    for k in args.k:
        for reach in args.reach:
            det = StateReferencedDetector(base, k=k, reach=None if reach.lower() == "none" else float(reach))
            CalibrationOptions().apply(det, splits)
            referenced = []
            for e in episodes:
                task = base.resolve_task(e.task)
                level = det.reference[task].level(features[e.name], k)
                referenced.append(replace(e, scores=e.scores - level, threshold=det.thresholds[task]))
            row(f"k={k} reach={reach}", summarize(referenced, det.window - 1))


if __name__ == "__main__":
    main()

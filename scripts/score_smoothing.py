"""Would a causal temporal aggregation of the per-window score, or one score scale for every task,
raise frame-level AUC / AP? A diagnosis.

    python scripts/score_smoothing.py --model runs/rcnf_per_task_h64 \
        --val runs/val_eval data/libero_anomaly10_val.h5 --test runs/eval data/libero_anomaly10.h5

Reads the per-frame score caches that ``rcnf-gym evaluate`` wrote for each benchmark, replaces each
frame's score by the max or the mean of the last k scores (causal: what a monitor could do online),
and prints the pooled AUC / AP per anomaly type and their average, from ``evaluate``'s own
``summarize``. k = 1 is the detector itself: ``evaluate``'s Table 1. k is to be chosen on
the validation rows; the test rows are only read for the chosen k.

The ``margin`` row scores each frame by how far it is above its task's calibrated threshold
(score - Upper_T): the pooled figures then rank frames as a per-task monitor's alarms do, whatever
each task's own score level (the per-task figures do not change). ``--model`` takes several runs.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from rcnf_gym.detectors import load
from rcnf_gym.eval.evaluate import cached_scores, checkpoint_path
from rcnf_gym.eval.metrics import EpisodeScores, summarize
from rcnf_gym.eval.offline import score_benchmark
from rcnf_gym.monitoring import detector_window

KS = (1, 3, 5, 10, 20, 40)
KINDS = ("gripper_open", "slippage", "spatial_misalignment", "average")


def causal(scores: np.ndarray, k: int, how: str) -> np.ndarray:
    """Each frame's max (or mean) over itself and the k - 1 frames before it.

    >>> causal(np.array([0.0, 3.0, 1.0, 0.0]), 2, "max").tolist()
    [0.0, 3.0, 3.0, 1.0]
    """
    padded = np.r_[np.full(k - 1, np.nan), scores]
    windows = np.lib.stride_tricks.sliding_window_view(padded, k)
    return np.nanmax(windows, axis=1) if how == "max" else np.nanmean(windows, axis=1)


def smoothed(episodes: list[EpisodeScores], k: int, how: str) -> list[EpisodeScores]:
    return [replace(e, scores=causal(e.scores, k, how)) for e in episodes]


def threshold_margin(episodes: list[EpisodeScores]) -> list[EpisodeScores]:
    """Each frame's score minus its episode's (task's) threshold; the threshold becomes 0.

    >>> e = EpisodeScores("e", "t", "", np.array([1.0, 4.0]), np.zeros(2), threshold=3.0)
    >>> threshold_margin([e])[0].scores.tolist()
    [-2.0, 1.0]
    """
    return [replace(e, scores=e.scores - e.threshold, threshold=0.0) for e in episodes]


def row(label: str, result: dict) -> str:
    cells = "  ".join(
        f"{kind} {result[kind]['auc']:.3f}/{result[kind]['ap']:.3f}" for kind in KINDS if kind in result
    )
    return f"{label}: {cells}"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--model", nargs="+", default=["runs/rcnf_per_task_h64"])
    parser.add_argument("--val", nargs=2, metavar=("EVAL_DIR", "BENCHMARK"), required=True)
    parser.add_argument("--test", nargs=2, metavar=("EVAL_DIR", "BENCHMARK"), default=None)
    args = parser.parse_args()
    sets = {"val": args.val} | ({"test": args.test} if args.test else {})
    for model in args.model:
        detector = load(checkpoint_path(model))
        warmup = detector_window(detector) - 1
        for split, (eval_dir, bench) in sets.items():
            try:
                cached = cached_scores(model, bench, eval_dir)
            except FileNotFoundError as err:
                raise SystemExit(f"error: {err}") from None
            episodes = list(score_benchmark(detector, bench, cached=cached))
            for how in ("max", "mean"):
                for k in KS:
                    result = summarize(smoothed(episodes, k, how), warmup)
                    print(row(f"{model} {split} {how:4s} k={k:2d}", result), flush=True)
            if all(np.ndim(e.threshold) == 0 for e in episodes):  # FailDetect's band has no one level
                print(row(f"{model} {split} margin     ", summarize(threshold_margin(episodes), warmup)))


if __name__ == "__main__":
    main()

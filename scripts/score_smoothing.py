"""Would a causal temporal aggregation of the per-window score raise frame-level AUC / AP? A diagnosis.

    python scripts/score_smoothing.py --model runs/rcnf_per_task_h64 \
        --val runs/val_eval data/libero_anomaly10_val.h5 --test runs/eval data/libero_anomaly10.h5

Reads the per-frame score caches that ``rcnf-gym evaluate`` wrote for each benchmark, replaces each
frame's score by the max or the mean of the last k scores (causal: what a monitor could do online),
and prints the pooled AUC / AP per anomaly type (each type's episodes, all their frames from the
first frame on, with the normal episodes of the same tasks, as ``evaluate`` pools them) and their
average. k = 1 is the detector itself and should give ``evaluate``'s Table 1. k is to be chosen on
the validation rows; the test rows are only read for the chosen k.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from sklearn.metrics import average_precision_score, roc_auc_score

from rcnf_gym.data.episodes import iter_episodes
from rcnf_gym.detectors import load
from rcnf_gym.eval.evaluate import checkpoint_path, detector_name, scoring_fingerprint

KS = (1, 3, 5, 10, 20, 40)


def causal(scores: np.ndarray, k: int, how: str) -> np.ndarray:
    """Each frame's max (or mean) over itself and the k - 1 frames before it.

    >>> causal(np.array([0.0, 3.0, 1.0, 0.0]), 2, "max").tolist()
    [0.0, 3.0, 3.0, 1.0]
    """
    out = np.empty_like(scores)
    for t in range(len(scores)):
        w = scores[max(0, t - k + 1) : t + 1]
        out[t] = w.max() if how == "max" else w.mean()
    return out


def load_benchmark(model: str, eval_dir: Path, benchmark: Path, warmup: int = 0) -> list[tuple]:
    """(task, anomaly type or "", per-frame labels, per-frame scores) of every episode, from frame ``warmup``."""
    detector = load(checkpoint_path(model))
    cache = eval_dir / "scores" / f"{detector_name(model)}-{scoring_fingerprint(detector, benchmark)}.npz"
    if not cache.is_file():
        raise SystemExit(f"error: no cached scores at {cache}; run `rcnf-gym evaluate` on {benchmark} first")
    with np.load(cache) as data:
        scores = {k: data[k] for k in data.files}
    out = []
    for name, e in iter_episodes(benchmark, keys=["phase"]):
        s, t_anomaly = scores[name].astype(np.float64), e["attrs"].get("t_anomaly")
        label = (
            (np.arange(len(s)) >= t_anomaly).astype(int) if t_anomaly is not None else np.zeros(len(s), int)
        )
        out.append((e["attrs"]["task_index"], e["attrs"].get("anomaly_type", ""), label, s, warmup))
    return out


def pooled(episodes: list[tuple], k: int, how: str) -> dict[str, tuple[float, float]]:
    figures = {}
    for kind in sorted({a for _, a, *_ in episodes if a}):
        tasks = {t for t, a, *_ in episodes if a == kind}
        y, s = [], []
        for task, a, label, scores, warmup in episodes:
            if task in tasks and a in (kind, ""):
                smooth = causal(np.nan_to_num(scores, nan=-1e9), k, how)[warmup:]
                y.append(label[warmup:]), s.append(smooth)
        y, s = np.concatenate(y), np.concatenate(s)
        figures[kind] = (roc_auc_score(y, s), average_precision_score(y, s))
    figures["average"] = tuple(np.mean([v[i] for v in figures.values()]) for i in (0, 1))
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--model", default="runs/rcnf_per_task_h64")
    parser.add_argument("--val", nargs=2, metavar=("EVAL_DIR", "BENCHMARK"), required=True)
    parser.add_argument("--test", nargs=2, metavar=("EVAL_DIR", "BENCHMARK"), default=None)
    parser.add_argument(
        "--warmup", type=int, default=0, help="leave out this many first frames (evaluate: 0)"
    )
    args = parser.parse_args()
    sets = {"val": args.val} | ({"test": args.test} if args.test else {})
    for split, (eval_dir, bench) in sets.items():
        episodes = load_benchmark(args.model, Path(eval_dir), Path(bench), args.warmup)
        for how in ("max", "mean"):
            for k in KS:
                f = pooled(episodes, k, how)
                cells = "  ".join(f"{kind} {auc:.3f}/{ap:.3f}" for kind, (auc, ap) in f.items())
                print(f"{split} {how:4s} k={k:2d}: {cells}", flush=True)


if __name__ == "__main__":
    main()

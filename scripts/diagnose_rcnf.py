"""Where an RC-NF run falls short: the README's "What the numbers say" figures come from here.

    python scripts/diagnose_rcnf.py [--model runs/rcnf] [--eval runs/eval]

Prints, after `rcnf-gym evaluate` has scored the benchmark (it reads the per-frame score cache):

- mean / median / p95 NLL of the demonstration splits (train, val, calib1, calib2, and the
  reference demonstrations on the test init states), every 8th window: overfitting or not;
- per task, the frame-level ROC-AUC of each anomaly type against that task's normal episodes, the
  normal episodes' score level and the task's calibrated threshold;
- the normal benchmark episodes whose score goes above 0, with the frame, the expert's phase there,
  and whether some of its object points were clipped at the image border;
- per task and expert phase (and averaged over the tasks), the ROC-AUC of that phase's frames
  against all of the task's normal frames: for the normal episodes' own phases (above 0.5: the hard
  negatives) and for each anomaly's labelled frames (which phases give the anomaly away), with each
  phase's frame count, share and median score;
- each anomaly's pooled AUC / AP with and without its grasp and lift frames.

Any trained detector can be diagnosed (`--model runs/mahalanobis`); the split levels and the spikes
above 0 are in RC-NF's units (NLL per number).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from sklearn.metrics import average_precision_score, roc_auc_score

from rcnf_gym.cli.train import task_names
from rcnf_gym.data.demos import HDF5WindowDataset, open_window_splits
from rcnf_gym.data.episodes import episode_index, iter_episodes
from rcnf_gym.detectors import load
from rcnf_gym.eval.evaluate import cached_scores, checkpoint_path

ANOMALIES = ("gripper_open", "slippage", "spatial_misalignment")


def split_levels(detector, demos: Path, stride: int) -> None:
    present = {a.get("task_name") for a in episode_index(demos).values()}
    tasks = [t for t in task_names("all") if t in present]  # the LIBERO-10 tasks the file has
    splits = dict(open_window_splits(demos, window=12, stride=stride, tasks=tasks))
    splits["test (reference demos)"] = HDF5WindowDataset(demos, 12, stride, splits=["test"], tasks=tasks)
    for name, dataset in splits.items():
        if not len(dataset):  # e.g. no reference demonstrations on the test init states
            continue
        s, _ = detector.score_dataset(dataset, 512)
        print(
            f"{name}: {len(s)} windows, mean {s.mean():.3f}, median {np.median(s):.3f}, p95 {np.percentile(s, 95):.3f}"
        )


def per_task(detector, scores: dict, benchmark: Path) -> None:
    episodes: dict[int, list] = {}
    spikes = []
    for name, e in iter_episodes(benchmark, keys=["actions", "phase", "points"]):
        attrs, s = e["attrs"], scores[name]
        labels = np.zeros(len(s), int)
        if attrs.get("anomaly_type"):
            labels[attrs["t_anomaly"] :] = 1
        elif s.max() > 0:
            k = int(np.argmax(s))
            clipped = bool((np.abs(e["points"][k]) > 0.999).any())
            spikes.append(
                f"{name}: max {s.max():.1f} at frame {k} ({e['phase'][k]}), clipped points {clipped}"
            )
        episodes.setdefault(attrs["task_index"], []).append(
            (attrs.get("anomaly_type", ""), s, labels, attrs["task_name"])
        )
    for task, eps in sorted(episodes.items()):
        normal = [(s, y) for kind, s, y, _ in eps if not kind]
        line = [f"task {task}:"]
        for kind in ANOMALIES:
            picked = [(s, y) for k, s, y, _ in eps if k == kind] + normal
            if len(picked) > len(normal):
                line.append(
                    f"{kind} AUC {roc_auc_score(np.concatenate([y for _, y in picked]), np.concatenate([s for s, _ in picked])):.3f}"
                )
        level = np.concatenate([s for s, _ in normal])
        line.append(
            f"normal mean {level.mean():.2f}, p95 {np.percentile(level, 95):.2f}, threshold {detector.threshold(eps[0][3]):.2f}"
        )
        print("  ".join(line))
    print(f"normal episodes with a score above 0 ({len(spikes)}):")
    for spike in spikes:
        print("  " + spike)


def _auc_against(level: np.ndarray, scores: np.ndarray) -> float:
    """ROC-AUC of ``scores`` (abnormal) against ``level`` (normal)."""
    return roc_auc_score(np.r_[np.zeros(len(level)), np.ones(len(scores))], np.r_[level, scores])


def phase_levels(scores: dict, benchmark: Path, warmup: int = 12, hidden=("grasp", "lift")) -> None:
    normal: dict[int, list] = {}
    frames: dict[tuple[int, str], list] = {}  # (task, "normal" or anomaly) -> [(phase, score)]
    for name, e in iter_episodes(benchmark, keys=["phase"]):
        attrs, s, phase = e["attrs"], scores[name], np.asarray(e["phase"]).astype(str)
        task, kind = attrs["task_index"], attrs.get("anomaly_type", "")
        keep = np.arange(len(s)) >= (attrs["t_anomaly"] if kind else warmup)
        if not kind:
            normal.setdefault(task, []).append(s[keep])
        frames.setdefault((task, kind or "normal"), []).append((phase[keep], s[keep]))
    print(
        "AUC of each expert phase's frames against the task's normal frames (anomalies: from t_anomaly on):"
    )
    by_phase: dict[tuple[str, str], list] = {}  # (kind, phase) -> the tasks' AUCs
    for (task, kind), eps in sorted(frames.items()):
        level = np.concatenate(normal[task])
        phase, s = np.concatenate([p for p, _ in eps]), np.concatenate([s for _, s in eps])
        cells = []
        for p in dict.fromkeys(phase):
            auc = _auc_against(level, s[phase == p])
            by_phase.setdefault((kind, p), []).append(auc)
            n = (phase == p).sum()
            cells.append(f"{p} {auc:.2f} ({n}, {n / len(phase):.0%}, median {np.median(s[phase == p]):.2f})")
        print(f"  task {task} {kind}: " + ", ".join(cells))
    for kind in dict.fromkeys(k for k, _ in by_phase):
        cells = [f"{p} {np.mean(a):.2f}" for (k, p), a in by_phase.items() if k == kind]
        print(f"  mean over tasks, {kind}: " + ", ".join(cells))
    print(
        f"pooled over its tasks, each anomaly's frames from t_anomaly on against those tasks' normal frames from {warmup} on:"
    )
    for kind in sorted({k for _, k in frames if k != "normal"}):
        tasks = [t for t, k in frames if k == kind]
        level = np.concatenate([s for t in tasks for s in normal[t]])
        eps = [ep for t in tasks for ep in frames[(t, kind)]]
        phase, s = np.concatenate([p for p, _ in eps]), np.concatenate([s for _, s in eps])
        shown = ~np.isin(phase, hidden)
        cells = []
        for label, pick in (("all frames", slice(None)), (f"without {'+'.join(hidden)}", shown)):
            y = np.r_[np.zeros(len(level)), np.ones(len(s[pick]))]
            both = np.r_[level, s[pick]]
            cells.append(
                f"{label}: AUC {roc_auc_score(y, both):.3f} AP {average_precision_score(y, both):.3f}"
            )
        print(f"  {kind} ({1 - shown.mean():.0%} of its frames in {'+'.join(hidden)}): " + "; ".join(cells))


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--model", default="runs/rcnf")
    parser.add_argument(
        "--eval", default="runs/eval", type=Path, help="the evaluate --out folder (its scores/)"
    )
    parser.add_argument("--demos", default="data/libero10_demos.h5", type=Path)
    parser.add_argument("--benchmark", default="data/libero_anomaly10.h5", type=Path)
    parser.add_argument("--stride", type=int, default=8)
    args = parser.parse_args()
    detector = load(checkpoint_path(args.model))
    try:
        scores = cached_scores(args.model, args.benchmark, args.eval)
    except FileNotFoundError as err:
        raise SystemExit(f"error: {err}") from None
    split_levels(detector, args.demos, args.stride)
    per_task(detector, scores, args.benchmark)
    phase_levels(scores, args.benchmark)


if __name__ == "__main__":
    main()

"""Where a detector falls short on a benchmark it was evaluated on (``rcnf-gym diagnose``), from the
per-frame scores ``rcnf-gym evaluate`` cached:

- :func:`split_levels`: the score level of each demonstration split (train, val, calib1, calib2,
  the reference demonstrations on the test init states): overfitting or not;
- :func:`task_rows`: per task, each anomaly's frame AUC / AP against the task's normal episodes,
  the normal score level and the task's threshold;
- :func:`normal_spikes`: the normal episodes whose score goes above a level (RC-NF: 0 nats per
  number), with the frame, the expert's phase there and whether object points were clipped;
- :func:`phase_table`: per task and expert phase (and averaged over the tasks), the AUC of that
  phase's frames against the task's normal frames, for the normal episodes' own phases (above 0.5:
  hard negatives) and each anomaly's labelled frames (which phases give it away);
- :func:`hidden_phases`: each anomaly's pooled AUC / AP with and without some phases' frames
  (grasp and lift: where an open gripper looks like an approach that pauses).

:func:`diagnose` runs them all; :func:`~rcnf_gym.eval.diagnose_report.diagnosis_markdown` writes
the result as a page. The score
smoothing table is :mod:`rcnf_gym.eval.diagnose_smoothing`.

>>> auc_against(np.array([0.0, 1.0]), np.array([2.0, 3.0]))
1.0
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from rcnf_gym.eval.metrics import EpisodeScores, frame_metrics, summarize

HIDDEN_PHASES = ("grasp", "lift")
"""The phases :func:`hidden_phases` leaves out by default: Gripper Open's first frames."""


def auc_against(normal: np.ndarray, abnormal: np.ndarray) -> float:
    """Frame ROC-AUC of the ``abnormal`` scores (positives) against the ``normal`` ones."""
    labels = np.r_[np.zeros(len(normal)), np.ones(len(abnormal))]
    return frame_metrics(np.r_[normal, abnormal], labels)["auc"]


def episode_frames(benchmark: str | Path) -> dict[str, dict]:
    """Per episode of a benchmark file: the expert's ``phase`` at each frame (``""`` where the file
    records none), whether some object point sits at the image border (``clipped``, |x| > 0.999)
    and the ``task_index``."""
    from rcnf_gym.data.episodes import open_episode_file, read_episode

    out = {}
    with open_episode_file(benchmark) as f:
        for name in sorted(f["episodes"]):
            group = f["episodes"][name]
            episode = read_episode(group, [k for k in ("phase", "points") if k in group])
            length = len(group["actions"])
            points = episode.get("points")
            out[name] = {
                "phase": np.asarray(episode.get("phase", np.full(length, "")), str),
                "clipped": np.zeros(length, bool)
                if points is None
                else (np.abs(points) > 0.999).reshape(length, -1).any(axis=1),
                "task_index": episode["attrs"].get("task_index", -1),
            }
    return out


def split_levels(detector, demos: str | Path, stride: int = 8, batch_size: int = 512) -> dict[str, dict]:
    """Score level (windows, mean, median, p95) of each demonstration split of ``demos``, every
    ``stride``-th window, on the tasks the detector is calibrated for (all the file's if it has no
    thresholds); a split with no windows is left out."""
    from rcnf_gym.data.demos import HDF5WindowDataset, open_window_splits
    from rcnf_gym.data.episodes import episode_index
    from rcnf_gym.monitoring import detector_window

    present = list(dict.fromkeys(a.get("task_name") for a in episode_index(demos).values()))
    known = getattr(detector, "thresholds", None) or {}
    tasks = [t for t in present if not known or detector.resolve_task(t) in known] or present
    window = detector_window(detector)
    splits = dict(open_window_splits(demos, window=window, stride=stride, tasks=tasks))
    splits["test (reference demos)"] = HDF5WindowDataset(demos, window, stride, splits=["test"], tasks=tasks)
    out = {}
    for name, dataset in splits.items():
        if not len(dataset):
            continue
        s, _ = detector.score_dataset(dataset, batch_size)
        out[name] = {
            "windows": len(s),
            "mean": float(s.mean()),
            "median": float(np.median(s)),
            "p95": float(np.percentile(s, 95)),
        }
    return out


def evaluated_episodes(
    run: str | Path, benchmark: str | Path, eval_dir: str | Path, unverified: bool = False
) -> tuple[object, list[EpisodeScores]]:
    """The detector of ``run`` and its scored episodes of ``benchmark``, from the score cache that
    ``rcnf-gym evaluate --out EVAL_DIR`` wrote (a :class:`~rcnf_gym.errors.MissingFileError` if it
    has none for these weights and this file): the episodes the cache holds (``evaluate --tasks``:
    only those tasks'). Episodes whose anomaly's outcome check failed are
    left out, as ``evaluate`` leaves them out, unless ``unverified`` is set."""
    from rcnf_gym.detectors import load
    from rcnf_gym.errors import MissingFileError
    from rcnf_gym.eval.evaluate import cached_scores, checkpoint_path
    from rcnf_gym.eval.offline import score_benchmark

    if not Path(eval_dir).is_dir():
        raise MissingFileError(eval_dir, "the output folder of `rcnf-gym evaluate --out EVAL_DIR`")
    try:
        scores = cached_scores(run, benchmark, eval_dir)
    except FileNotFoundError as err:
        raise MissingFileError(
            Path(eval_dir) / "scores",
            f"the scores of {str(run)!r} on {str(benchmark)!r} cached there (run `rcnf-gym evaluate "
            f"--benchmark {benchmark} --detectors {run} --out {eval_dir}` first)",
        ) from err
    detector = load(checkpoint_path(run))
    # the episodes cached only: after `evaluate --tasks`, those tasks' (nothing is scored here)
    episodes = list(score_benchmark(detector, benchmark, cached=scores, names=list(scores)))
    return detector, [e for e in episodes if unverified or e.verified is not False]


def _task_label(task: str, frames: Mapping[str, dict], episodes: Sequence[EpisodeScores]) -> str:
    index = next((frames[e.name]["task_index"] for e in episodes if e.task == task and e.name in frames), -1)
    return f"task {index}" if index is not None and index >= 0 else task


def task_rows(
    episodes: Sequence[EpisodeScores], frames: Mapping[str, dict] | None = None, warmup: int = 0
) -> list[dict]:
    """Per task: each anomaly's frame AUC / AP against the task's normal episodes (``summarize``'s
    ``per_task``), the normal episodes' mean and p95 score and the task's threshold (``None``
    where it varies over the frames: FailDetect's band)."""
    results = summarize(episodes, warmup)
    rows = []
    for task in dict.fromkeys(e.task for e in episodes):
        normal = [e for e in episodes if e.task == task and not e.anomaly]
        level = np.concatenate([e.scores for e in normal]) if normal else np.zeros(0)
        threshold = next(e.threshold for e in episodes if e.task == task)
        rows.append(
            {
                "task": task,
                "label": _task_label(task, frames or {}, episodes),
                "anomalies": {
                    kind: {"auc": r["per_task"][task]["auc"], "ap": r["per_task"][task]["ap"]}
                    for kind, r in results.items()
                    if kind != "average" and task in r["per_task"]
                },
                "normal_mean": float(level.mean()) if len(level) else float("nan"),
                "normal_p95": float(np.percentile(level, 95)) if len(level) else float("nan"),
                "threshold": float(threshold) if np.ndim(threshold) == 0 else None,
            }
        )
    return rows


def normal_spikes(
    episodes: Sequence[EpisodeScores], frames: Mapping[str, dict], level: float = 0.0
) -> list[dict]:
    """The normal episodes whose highest score is above ``level``: where, in which phase, and
    whether some object point was clipped at the image border there."""
    out = []
    for e in episodes:
        if e.anomaly or not len(e.scores) or e.scores.max() <= level:
            continue
        k = int(np.argmax(e.scores))
        info = frames[e.name]
        out.append(
            {
                "episode": e.name,
                "max": float(e.scores[k]),
                "frame": k,
                "phase": str(info["phase"][k]),
                "clipped": bool(info["clipped"][k]),
            }
        )
    return out


def _labelled_frames(
    episodes: Sequence[EpisodeScores], frames: Mapping[str, dict], warmup: int
) -> tuple[dict[str, list], dict[tuple[str, str], list]]:
    """The normal episodes' scores per task (from ``warmup`` on), and (phase, score) arrays per
    (task, ``"normal"`` or anomaly): a normal episode's frames from ``warmup`` on, an anomalous
    one's from its ``t_anomaly`` on."""
    normal: dict[str, list] = {}
    labelled: dict[tuple[str, str], list] = {}
    for e in episodes:
        keep = np.arange(len(e.scores)) >= (e.t_anomaly if e.anomaly else warmup)
        if not e.anomaly:
            normal.setdefault(e.task, []).append(e.scores[keep])
        phase = frames[e.name]["phase"]
        labelled.setdefault((e.task, e.anomaly or "normal"), []).append((phase[keep], e.scores[keep]))
    return normal, labelled


def phase_table(episodes: Sequence[EpisodeScores], frames: Mapping[str, dict], warmup: int) -> dict:
    """Per (task, kind): for each expert phase, the AUC of its frames against all of the task's
    normal frames from ``warmup`` on, its frame count, share and median score (``kind``:
    ``"normal"``, the normal episodes' own phases, or an anomaly, its frames from ``t_anomaly`` on);
    ``mean``: each phase's AUC averaged over the tasks, per kind."""
    normal, labelled = _labelled_frames(episodes, frames, warmup)
    rows, by_phase = [], {}
    for (task, kind), parts in labelled.items():
        if task not in normal:  # no normal episode of this task to compare with
            continue
        level = np.concatenate(normal[task])
        phase = np.concatenate([p for p, _ in parts])
        scores = np.concatenate([s for _, s in parts])
        cells = {}
        for p in dict.fromkeys(phase.tolist()):
            picked = scores[phase == p]
            cells[p] = {
                "auc": auc_against(level, picked),
                "frames": int(len(picked)),
                "share": float(len(picked) / len(phase)),
                "median": float(np.median(picked)),
            }
            by_phase.setdefault(kind, {}).setdefault(p, []).append(cells[p]["auc"])
        rows.append(
            {"task": task, "label": _task_label(task, frames, episodes), "kind": kind, "phases": cells}
        )
    mean = {kind: {p: float(np.mean(a)) for p, a in phases.items()} for kind, phases in by_phase.items()}
    return {"rows": rows, "mean": mean}


def hidden_phases(
    episodes: Sequence[EpisodeScores],
    frames: Mapping[str, dict],
    warmup: int,
    hidden: Sequence[str] = HIDDEN_PHASES,
) -> dict[str, dict]:
    """Each anomaly's frames from ``t_anomaly`` on, pooled over its tasks, against those tasks'
    normal frames from ``warmup`` on: AUC / AP with all of them and without the ``hidden`` phases'
    frames, and the share of its frames in those phases."""
    normal, labelled = _labelled_frames(episodes, frames, warmup)
    out = {}
    for kind in sorted({k for _, k in labelled if k != "normal"}):
        tasks = [t for t, k in labelled if k == kind and t in normal]
        if not tasks:
            continue
        level = np.concatenate([s for t in tasks for s in normal[t]])
        parts = [part for t in tasks for part in labelled[(t, kind)]]
        phase = np.concatenate([p for p, _ in parts])
        scores = np.concatenate([s for _, s in parts])
        shown = ~np.isin(phase, list(hidden))
        row = {"hidden_share": float(1 - shown.mean()) if len(shown) else float("nan")}
        for label, pick in (("all", np.ones_like(shown)), ("without", shown)):
            if not pick.any():
                row[label] = {"auc": float("nan"), "ap": float("nan")}
                continue
            labels = np.r_[np.zeros(len(level)), np.ones(int(pick.sum()))]
            m = frame_metrics(np.r_[level, scores[pick]], labels)
            row[label] = {"auc": m["auc"], "ap": m["ap"]}
        out[kind] = row
    return out


def diagnose(
    detector,
    episodes: Sequence[EpisodeScores],
    benchmark: str | Path,
    demos: str | Path | None = None,
    stride: int = 8,
    spike_level: float = 0.0,
    hidden: Sequence[str] = HIDDEN_PHASES,
) -> dict:
    """Every part of the diagnosis of ``detector``'s scored ``episodes`` of ``benchmark``
    (``score_benchmark(detector, benchmark, cached=...)``); ``demos``: also the split levels.
    Frames before the detector's first full window (T - 1) are left out of the normal levels."""
    from rcnf_gym.monitoring import detector_warmup

    warmup = detector_warmup(detector)
    frames = episode_frames(benchmark)
    return {
        "warmup": warmup,
        "splits": split_levels(detector, demos, stride) if demos is not None else None,
        "tasks": task_rows(episodes, frames, warmup),
        "spike_level": spike_level,
        "spikes": normal_spikes(episodes, frames, spike_level),
        "phases": phase_table(episodes, frames, warmup),
        "hidden": list(hidden),
        "without_hidden": hidden_phases(episodes, frames, warmup, hidden),
    }

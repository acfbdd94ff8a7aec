"""Benchmark metrics from per-frame scores: frame-level ROC-AUC / AP (scikit-learn), per-episode
TPR / TNR at a threshold, detection delay and false alarms; onset AUC / AP (the first
:data:`ONSET_FRAMES` frames from ``t_anomaly``) and the share detected within :data:`PROMPT_STEPS` steps.

>>> import numpy as np
>>> frame_metrics(np.array([0.1, 0.2, 0.9, 0.8]), np.array([0, 0, 1, 1]))
{'auc': 1.0, 'ap': 1.0, 'frames': 4, 'abnormal_frames': 2}
>>> episode_outcome(np.array([0, 0, 1, 1, 1]), t_anomaly=3, warmup=0)
{'detected': True, 'delay_steps': 0, 'false_alarms_before': 1}
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

ONSET_FRAMES = 40  # onset AUC/AP: the first 40 frames from t_anomaly against the normal frames
PROMPT_STEPS = 20  # "detected within 20 steps of t_anomaly": early enough for a recovery handler
CONTROL_PERIOD_MS = 50.0  # LIBERO runs its controller at 20 Hz (Fetch at 25 Hz: TaskSpec.control_period_ms)


def control_period_ms(task: str) -> float:
    """Milliseconds per env step of a task (by name); LIBERO's 50 ms for a name no task has.

    >>> control_period_ms("FetchPickAndPlace"), control_period_ms("my_own_task")
    (40.0, 50.0)
    """
    from rcnf_gym.envs.tasks import find_task

    spec = find_task(task)
    return CONTROL_PERIOD_MS if spec is None else float(spec.control_period_ms)


def frame_metrics(scores: np.ndarray, labels: np.ndarray) -> dict[str, float]:
    """Frame-level ROC-AUC and average precision (abnormal = positive class)."""
    from sklearn.metrics import average_precision_score, roc_auc_score

    scores, labels = np.asarray(scores, dtype=np.float64), np.asarray(labels, dtype=np.int64)
    if scores.shape != labels.shape:
        raise ValueError(f"scores {scores.shape} and labels {labels.shape} must have the same shape")
    if not np.isfinite(scores).all():
        raise ValueError("scores contain NaN or inf")
    if len(np.unique(labels)) < 2:
        raise ValueError("frame metrics need both normal and abnormal frames")
    return {
        "auc": float(roc_auc_score(labels, scores)),
        "ap": float(average_precision_score(labels, scores)),
        "frames": int(len(labels)),
        "abnormal_frames": int(labels.sum()),
    }


def onset_metrics(
    abnormal: Iterable[EpisodeScores], normal: Iterable[EpisodeScores], frames: int = ONSET_FRAMES
) -> dict[str, float]:
    """Frame AUC/AP of the first ``frames`` frames from each episode's ``t_anomaly`` against every
    frame of the normal episodes: how well a detector separates the anomaly's onset, not its aftermath.

    >>> a = EpisodeScores("a", "t", "x", np.array([0.1, 0.1, 0.9, 0.2]), np.array([0, 0, 1, 1]), 0.5, t_anomaly=2)
    >>> n = EpisodeScores("n", "t", "", np.array([0.1, 0.3]), np.array([0, 0]), 0.5)
    >>> onset_metrics([a], [n], frames=1)["auc"]
    1.0
    """
    onset = [e.scores[e.t_anomaly : e.t_anomaly + frames] for e in abnormal if e.t_anomaly >= 0]
    base = [e.scores for e in normal]
    if not onset or not base:
        return {"auc": float("nan"), "ap": float("nan")}
    scores = np.concatenate([*onset, *base])
    labels = np.concatenate(
        [np.ones(sum(map(len, onset)), np.int64), np.zeros(sum(map(len, base)), np.int64)]
    )
    m = frame_metrics(scores, labels)
    return {"auc": m["auc"], "ap": m["ap"]}


def alarm_onsets(alarms: np.ndarray) -> int:
    """How many separate alarms (rising edges) a boolean alarm sequence holds."""
    a = np.asarray(alarms, dtype=bool)
    return int(a[0]) + int(np.sum(a[1:] & ~a[:-1])) if a.size else 0


def episode_outcome(alarms: np.ndarray, t_anomaly: int, warmup: int = 0) -> dict[str, object]:
    """For one anomalous episode: detected (an alarm at or after ``t_anomaly``), delay, early alarms."""
    a = np.asarray(alarms, dtype=bool).copy()
    a[:warmup] = False
    after = np.nonzero(a[t_anomaly:])[0]
    return {
        "detected": bool(after.size),
        "delay_steps": int(after[0]) if after.size else None,
        "false_alarms_before": alarm_onsets(a[:t_anomaly]),
    }


@dataclass
class EpisodeScores:
    """One benchmark episode's per-frame scores, labels and alarms."""

    name: str
    task: str
    anomaly: str  # "" for a normal episode
    scores: np.ndarray
    labels: np.ndarray
    threshold: float | np.ndarray  # one per task, or one per frame (FailDetect's band)
    t_anomaly: int = -1
    params: dict = field(default_factory=dict)
    verified: bool | None = None  # whether the anomaly's outcome check held (None: normal or unchecked)

    def alarms(self, warmup: int) -> np.ndarray:
        a = self.scores > self.threshold
        a[:warmup] = False
        return a


def summarize(episodes: Iterable[EpisodeScores], warmup: int) -> dict[str, dict]:
    """Table-1 metrics per anomaly type (and their average): frame AUC/AP and per-episode stats.

    Each anomaly type is scored on its anomalous episodes together with the normal episodes of the
    same tasks (``auc``, ``ap``: all those frames pooled), and per task (``per_task``: each task's
    anomalous episodes against its own normal ones; ``task_auc``, ``task_ap``: their mean). The
    pooled figures also ask that scores mean the same on every task; the per-task ones do not, which
    matters for detectors whose score scale differs between tasks (one model per task).
    """
    episodes = list(episodes)
    normals = [e for e in episodes if not e.anomaly]
    kinds = sorted({e.anomaly for e in episodes if e.anomaly})
    out: dict[str, dict] = {}
    for kind in kinds:
        abnormal = [e for e in episodes if e.anomaly == kind]
        tasks = {e.task for e in abnormal}
        normal = [e for e in normals if e.task in tasks]
        group = abnormal + normal
        row = frame_metrics(
            np.concatenate([e.scores for e in group]), np.concatenate([e.labels for e in group])
        )
        row["per_task"] = {}
        for task in sorted(tasks):
            labels = np.concatenate([e.labels for e in group if e.task == task])
            if 0 < labels.sum() < len(labels):  # a task whose frames are all abnormal has no AUC
                scores = np.concatenate([e.scores for e in group if e.task == task])
                row["per_task"][task] = frame_metrics(scores, labels)
        per_task = list(row["per_task"].values())
        row["task_auc"] = float(np.mean([m["auc"] for m in per_task])) if per_task else float("nan")
        row["task_ap"] = float(np.mean([m["ap"] for m in per_task])) if per_task else float("nan")
        onset = onset_metrics(abnormal, normal)
        row["onset_auc"], row["onset_ap"] = onset["auc"], onset["ap"]
        outcomes = [episode_outcome(e.alarms(warmup), e.t_anomaly) for e in abnormal]
        delays = [o["delay_steps"] for o in outcomes if o["detected"]]
        delays_ms = [
            o["delay_steps"] * control_period_ms(e.task)
            for o, e in zip(outcomes, abnormal, strict=True)
            if o["detected"]
        ]
        row.update(
            episodes=len(abnormal),
            normal_episodes=len(normal),
            tpr=float(np.mean([o["detected"] for o in outcomes])),
            detected_within_20=float(
                np.mean([o["detected"] and o["delay_steps"] <= PROMPT_STEPS for o in outcomes])
            ),
            tnr=float(np.mean([alarm_onsets(e.alarms(warmup)) == 0 for e in normal]))
            if normal
            else float("nan"),
            delay_steps=float(np.mean(delays)) if delays else float("nan"),
            delay_ms=float(np.mean(delays_ms)) if delays else float("nan"),
            false_alarms_per_normal_episode=(
                float(np.mean([alarm_onsets(e.alarms(warmup)) for e in normal])) if normal else float("nan")
            ),
        )
        out[kind] = row
    if kinds:
        out["average"] = {
            key: float(np.nanmean([out[k][key] for k in kinds]))
            for key in (
                "auc",
                "ap",
                "task_auc",
                "task_ap",
                "onset_auc",
                "onset_ap",
                "tpr",
                "tnr",
                "detected_within_20",
            )
        }
    return out

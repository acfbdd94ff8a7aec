"""``StateReferencedDetector``: any detector's score, relative to the normal score of similar robot states.

Why: a detector's raw score also says how predictable a phase of the task is. RC-NF's NLL of a normal
retreat (an open gripper moving away while a released object settles) is as high as that of a
Gripper Open anomaly during transport, so a threshold-free ranking over whole episodes (frame-level
AUC / AP) and a static threshold both mix them up. This wrapper subtracts from each window's score
the mean score of the ``k`` calibration windows of its task whose robot state is closest (the
window's last robot state and its change over the window, standardised per task): what is left is
how much more anomalous the window looks than normal windows did *in that situation*. It is the
robot-state analogue of FailDetect's time-varying band, computed from normal episodes only. A
window whose robot state is further from the reference than normal windows are (``reach``: that
quantile of their k-th-neighbour distances) is in a situation the reference has not seen, and its
level gives way to the task's median score: an unfamiliar robot state keeps its base score's
evidence instead of borrowing the level of whatever phase happens to be nearest.

:meth:`calibrate` keeps the calibration windows as the reference and sets the thresholds on their
referenced scores. Each calibration window is referenced against the *other* episodes (with
``pooled=False``, the paper's split: the reference is calib1, the thresholds come from calib2), so a
window is never compared with itself.

>>> import numpy as np
>>> from rcnf_gym.data.windows import ArrayWindowDataset
>>> from rcnf_gym.detectors.baselines import KNNDetector
>>> rng = np.random.default_rng(0)
>>> def windows(n):
...     return ArrayWindowDataset(rng.normal(size=(n, 4, 3, 2)), rng.normal(size=(n, 4, 16)),
...                               ["a"] * n, episode=np.arange(n) // 5)
>>> det = StateReferencedDetector(KNNDetector(k=3).fit(windows(40)), k=5)
>>> thresholds = det.calibrate(windows(30), windows(30), alpha=0.2)
>>> det.score(windows(2).get_batch([0, 1])).shape
(2,)
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Iterator, Mapping
from typing import Any

import numpy as np

from rcnf_gym.data.windows import WindowDataset, check_batch, iter_batches
from rcnf_gym.detectors.base import (
    CheckpointError,
    Detector,
    calibration_mode,
    checked_checkpoint,
    detector_class,
)


def state_features(robot_state: Any) -> np.ndarray:
    """What a window is referenced by: its last robot state and that state's change over the window.

    >>> state_features(np.arange(12.0).reshape(1, 3, 4)).tolist()
    [[8.0, 9.0, 10.0, 11.0, 8.0, 8.0, 8.0, 8.0]]
    """
    if hasattr(robot_state, "detach"):
        robot_state = robot_state.detach().cpu().numpy()
    rs = np.asarray(robot_state, dtype=np.float64)
    if rs.ndim != 3:
        raise ValueError(f"robot_state must have shape (B, T, D); got {rs.shape}")
    return np.concatenate([rs[:, -1], rs[:, -1] - rs[:, 0]], axis=1)


class _Reference:
    """One task's normal windows: their standardised state features and their base scores.

    ``reach``: the distance to the k-th nearest reference window within which normal windows lie
    (a quantile, set by calibration). A query further away than that is in a robot state the
    reference has not seen, whose local level says little; its level gives way to the task's
    median score (weight on the local level exp(-(d / reach - 1)^2): 0.37 at twice the reach, 0.02
    at three times).
    """

    CHUNK = 1024  # queries per distance matrix (1024 x ~5,000 reference windows: ~40 MB)

    def __init__(self, features, scores, center=None, scale=None, reach: float | None = None) -> None:
        self.features = np.asarray(features, dtype=np.float64)
        self.scores = np.asarray(scores, dtype=np.float64)
        if center is None:
            center, spread = self.features.mean(axis=0), self.features.std(axis=0)
            scale = np.where(spread > 1e-9, spread, 1.0)  # a state that never changes: left as is
        self.center, self.scale = center, scale
        self.reach = reach
        self.typical = float(np.median(self.scores))
        self._points = self._standard(self.features)
        self._norms = (self._points**2).sum(axis=1)

    def _standard(self, features: np.ndarray) -> np.ndarray:
        return (features - self.center) / self.scale

    def neighbours(self, features: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Each query's mean score over its ``k`` nearest reference windows, and its distance to the
        k-th of them (Euclidean, standardised features; brute force: a few ms for ~5,000 windows)."""
        k = min(k, len(self.scores))
        queries = self._standard(np.asarray(features, dtype=np.float64))
        mean, reach = np.empty(len(queries)), np.empty(len(queries))
        for start in range(0, len(queries), self.CHUNK):
            q = queries[start : start + self.CHUNK]
            squared = self._norms[None, :] - 2.0 * q @ self._points.T + (q**2).sum(axis=1)[:, None]
            nearest = np.argpartition(squared, k - 1, axis=1)[:, :k]
            mean[start : start + len(q)] = self.scores[nearest].mean(axis=1)
            kth = np.take_along_axis(squared, nearest, axis=1).max(axis=1)
            reach[start : start + len(q)] = np.sqrt(np.maximum(kth, 0.0))
        return mean, reach

    def blend(self, local: np.ndarray, distance: np.ndarray) -> np.ndarray:
        """The local level where the query is within reach, the task's median score far beyond it."""
        if self.reach is None:
            return local
        trust = np.exp(-(np.maximum(distance / max(self.reach, 1e-12) - 1.0, 0.0) ** 2))
        return trust * local + (1.0 - trust) * self.typical

    def level(self, features: np.ndarray, k: int) -> np.ndarray:
        """The normal score level at each query's robot state."""
        return self.blend(*self.neighbours(features, k))

    def neighbours_without(
        self, features: np.ndarray, own: np.ndarray, groups: np.ndarray, k: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`neighbours` of reference windows themselves, each against the other groups (episodes)."""
        mean, reach = np.empty(len(features)), np.empty(len(features))
        for group in np.unique(groups):
            mine = own == group
            others = groups != group
            if not others.any():
                raise ValueError(
                    "referencing calibration windows against the other episodes needs at least two "
                    f"episodes of a task; episode {group!r} is its task's only one"
                )
            # the other episodes, standardised as the whole task is
            sub = _Reference(self.features[others], self.scores[others], self.center, self.scale)
            mean[mine], reach[mine] = sub.neighbours(features[mine], k)
        return mean, reach


class StateReferencedDetector(Detector):
    """``base``'s score minus the mean calibration score of the ``k`` windows with the closest robot state."""

    kind = "state_referenced"

    def __init__(self, base: Detector, k: int = 5, reach: float | None = 0.9) -> None:
        from rcnf_gym.monitoring import detector_warmup, detector_window

        super().__init__()
        if not isinstance(base, Detector):
            raise TypeError(f"base must be a Detector; got {type(base).__name__}")
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
            raise ValueError(f"k must be a positive int (neighbours averaged); got {k!r}")
        if reach is not None and not 0.0 < reach < 1.0:
            raise ValueError(f"reach must be a quantile in (0, 1), or None; got {reach!r}")
        self.base = base
        self.k = int(k)
        self.reach = None if reach is None else float(reach)
        self.window = detector_window(base)
        self.warmup = detector_warmup(base)
        self.reference: dict[str, _Reference] = {}

    @property
    def tasks(self) -> list[str]:
        """The base detector's tasks."""
        return list(getattr(self.base, "tasks", None) or self.reference)

    def resolve_task(self, task: str) -> str:
        return self.base.resolve_task(task)

    def fit(
        self, train: WindowDataset, val: WindowDataset | None = None, **kw: Any
    ) -> StateReferencedDetector:
        """Train the base detector (the reference comes with :meth:`calibrate`)."""
        self.base.fit(train, val, **kw)
        return self

    def _check_reference(self) -> None:
        if not self.reference:
            raise RuntimeError("StateReferencedDetector has no reference yet: call calibrate(s1, s2) first")

    def score(self, batch: Mapping[str, Any]) -> np.ndarray:
        """Each window's base score minus its task's normal level at that robot state, float64 ``(B,)``."""
        check_batch(batch, window=self.window)
        self._check_reference()
        return self.referenced(self.base.score(batch), batch)

    def referenced(self, base_scores: Any, batch: Mapping[str, Any]) -> np.ndarray:
        """:meth:`score` from the base detector's scores of ``batch`` (which needs only its
        ``robot_state`` and ``task``): how an evaluation that has the base's scores already gets
        these without running the base again."""
        scores = np.array(base_scores, dtype=np.float64)
        features = state_features(batch["robot_state"])
        if scores.shape != (len(features),):
            raise ValueError(
                f"base_scores must have shape ({len(features)},), one per window of the batch; "
                f"got {scores.shape}"
            )
        self._check_reference()
        keys = np.array([self.resolve_task(t) for t in batch["task"]], dtype=object)
        for key in dict.fromkeys(keys):
            if key not in self.reference:
                raise KeyError(
                    f"no reference windows for task {key!r}; referenced tasks: {sorted(self.reference)}"
                )
            idx = np.flatnonzero(keys == key)
            scores[idx] -= self.reference[key].level(features[idx], self.k)
        return scores

    def _windows(self, dataset: WindowDataset, batch_size: int, prefix: str) -> dict[str, Any]:
        """Base scores, state features, task keys and episode ids (``None`` if absent) of ``dataset``."""
        scores, tasks, episodes = self.base._score_windows(dataset, batch_size)
        if not len(scores):
            raise ValueError(f"calibration split {prefix} has no windows")
        features = [state_features(batch["robot_state"]) for batch in iter_batches(dataset, batch_size)]
        return {
            "scores": scores,
            "features": np.concatenate(features),
            "tasks": np.array(tasks, dtype=object),
            "episodes": None
            if episodes is None
            else np.array([f"{prefix}/{e}" for e in episodes], dtype=object),
        }

    def calibration_windows(self, s1: WindowDataset, s2: WindowDataset, batch_size: int = 256) -> list[dict]:
        """The base detector's scores (and the state features, tasks, episodes) of the calibration
        splits' windows: what :meth:`calibrate_on` needs. The base runs here, once; every setting of
        ``k`` and ``reach`` calibrated on them (:func:`calibrated_settings`) reuses them."""
        parts = [self._windows(s, batch_size, name) for s, name in ((s1, "s1"), (s2, "s2"))]
        for part, split in zip(parts, (s1, s2), strict=True):
            part["n"] = len(split)
        return parts

    def calibrate_on(
        self, parts: list[dict], alpha: float = 0.05, level: str = "episode", pooled: bool | None = None
    ) -> dict[str, float]:
        """:meth:`calibrate` from :meth:`calibration_windows` (of a detector with the same base)."""
        pooled = calibration_mode(level, pooled)
        self._calibrate_on(parts, alpha, level, pooled)
        self.calibration.update(n_s1=parts[0]["n"], n_s2=parts[1]["n"])
        return dict(self.thresholds)

    def calibrate(
        self,
        s1: WindowDataset,
        s2: WindowDataset,
        alpha: float = 0.05,
        batch_size: int = 256,
        level: str = "episode",
        pooled: bool | None = None,
    ) -> dict[str, float]:
        """Keep the calibration windows as each task's reference; set Upper_T on their referenced scores.

        ``pooled`` (default): both splits are the reference and give the deviations, each window
        referenced against its task's other episodes. ``pooled=False``: calib1 is the reference,
        calib2's referenced scores give the deviations. ``alpha`` and ``level`` as in
        :meth:`Detector.calibrate`.
        """
        calibration_mode(level, pooled)  # a bad combination refused before the base scores
        return self.calibrate_on(self.calibration_windows(s1, s2, batch_size), alpha, level, pooled)

    def _calibrate_on(self, parts: list[dict[str, Any]], alpha: float, level: str, pooled: bool) -> None:
        """:meth:`calibrate` on the splits' scores and features (:meth:`_windows`)."""
        from rcnf_gym.detectors.calibration import task_thresholds

        if pooled:
            ref = {key: np.concatenate([p[key] for p in parts]) for key in ("scores", "features", "tasks")}
            episodes = [p["episodes"] for p in parts]
            if any(e is None for e in episodes):
                raise ValueError(
                    "pooled calibration references each window against its task's other episodes, so "
                    "the windows need their 'episode' id (HDF5WindowDataset and "
                    "ArrayWindowDataset.from_episodes give it); or pass pooled=False"
                )
            ref["episodes"] = np.concatenate(episodes)
            judged = ref
        else:
            ref, judged = parts
        only1, only2 = (
            sorted(set(ref["tasks"]) - set(judged["tasks"])),
            sorted(set(judged["tasks"]) - set(ref["tasks"])),
        )
        if only1 or only2:
            raise ValueError(
                f"each task needs windows in both splits; only in S1: {only1}, only in S2: {only2}"
            )
        if level == "episode" and judged["episodes"] is None:
            raise ValueError(
                "level='episode' needs each calibration window's 'episode' id; pass level='window' "
                "to calibrate per window"
            )
        self.reference = {}
        margins = np.empty(len(judged["scores"]))
        for task in dict.fromkeys(ref["tasks"]):
            mine = ref["tasks"] == task
            reference = _Reference(ref["features"][mine], ref["scores"][mine])
            self.reference[str(task)] = reference
            out = judged["tasks"] == task
            if pooled:
                local, distance = reference.neighbours_without(
                    judged["features"][out], judged["episodes"][out], ref["episodes"][mine], self.k
                )
            else:
                local, distance = reference.neighbours(judged["features"][out], self.k)
            if self.reach is not None:  # how far normal windows lie from the reference
                reference.reach = float(np.quantile(distance, self.reach))
            margins[out] = judged["scores"][out] - reference.blend(local, distance)
        tasks = list(judged["tasks"])
        episodes = None if level == "window" else list(judged["episodes"])
        self.thresholds = task_thresholds(margins, tasks, margins, tasks, alpha=alpha, episodes_s2=episodes)
        self.calibration = {
            "alpha": float(alpha),
            "level": level,
            "pooled": pooled,
            "reference": "state",
            "k": self.k,
            "reach": self.reach,
        }
        if episodes is not None:
            self.calibration["n_episodes"] = len(set(episodes))

    def checkpoint(self) -> dict[str, Any]:
        import torch

        return {
            "config": {"k": self.k, "reach": self.reach, "window": self.window},
            "state_dict": {},
            "base": self.base.full_checkpoint(),
            "reference": {
                task: {
                    "features": torch.from_numpy(np.ascontiguousarray(ref.features)),
                    "scores": torch.from_numpy(np.ascontiguousarray(ref.scores)),
                    "reach": ref.reach,
                }
                for task, ref in self.reference.items()
            },
        }

    @classmethod
    def from_checkpoint(cls, ckpt: Mapping[str, Any]) -> StateReferencedDetector:
        base, reference = ckpt.get("base"), ckpt.get("reference")
        if not isinstance(reference, Mapping):
            raise CheckpointError("a 'state_referenced' checkpoint needs a 'reference' mapping")
        base = checked_checkpoint(base, "its base detector")
        config = ckpt["config"]
        det = cls(
            detector_class(base["kind"]).from_checkpoint(base), k=int(config["k"]), reach=config.get("reach")
        )
        det.reference = {
            str(task): _Reference(
                np.asarray(ref["features"]), np.asarray(ref["scores"]), reach=ref.get("reach")
            )
            for task, ref in reference.items()
        }
        det._restore_common(ckpt)
        return det


def calibrated_settings(
    base: Detector,
    s1: WindowDataset,
    s2: WindowDataset,
    settings: Iterable[tuple[int, float | None]],
    alpha: float = 0.05,
    batch_size: int = 256,
    level: str = "episode",
    pooled: bool | None = None,
) -> Iterator[StateReferencedDetector]:
    """One calibrated :class:`StateReferencedDetector` of ``base`` per ``(k, reach)`` of
    ``settings``, in order; the base scores the calibration windows once, not once a setting.

    >>> from rcnf_gym.data.windows import ArrayWindowDataset
    >>> from rcnf_gym.detectors.baselines import KNNDetector
    >>> rng = np.random.default_rng(0)
    >>> def windows(n):
    ...     return ArrayWindowDataset(rng.normal(size=(n, 4, 3, 2)), rng.normal(size=(n, 4, 16)),
    ...                               ["a"] * n, episode=np.arange(n) // 5)
    >>> base = KNNDetector(k=3).fit(windows(40))
    >>> [(d.k, d.reach) for d in calibrated_settings(base, windows(30), windows(30), [(1, None), (5, 0.9)])]
    [(1, None), (5, 0.9)]
    """
    settings = [(k, reach) for k, reach in settings]
    for k, reach in settings:  # every setting checked before the base scores
        StateReferencedDetector(base, k=k, reach=reach)
    calibration_mode(level, pooled)
    parts = None
    for k, reach in settings:  # one detector's reference in memory at a time (the caller keeps any)
        det = StateReferencedDetector(base, k=k, reach=reach)
        parts = parts or det.calibration_windows(s1, s2, batch_size)
        det.calibrate_on(parts, alpha, level, pooled)
        yield det


def fewest_reference_windows(splits: Mapping[str, Any], split_calibration: bool = False) -> int | None:
    """The fewest reference windows a calibration window of any task is compared with: its task's
    calib1 windows (``split_calibration``, the paper's split), or its task's windows of the other episodes of both
    splits; ``None`` where the datasets do not say (the check is then left to the detector)."""
    per_episode: Counter = Counter()  # (task, split, episode) -> windows
    for name in ("calib1", "calib2"):
        counts = _episode_window_counts(splits[name])
        if counts is None:
            return None
        per_episode.update({(task, name, ep): n for (task, ep), n in counts.items()})
    totals: Counter = Counter()
    largest: dict[str, int] = {}
    for (task, split, _), n in per_episode.items():
        if split_calibration and split != "calib1":
            continue
        totals[task] += n
        largest[task] = max(largest.get(task, 0), n)
    if not totals:
        return None
    if split_calibration:
        return min(totals.values())
    return min(totals[t] - largest[t] for t in totals)


def _episode_window_counts(dataset: Any) -> dict[tuple[str, Any], int] | None:
    """Windows per (task, episode) of a window dataset, without reading its arrays."""
    rows, names = getattr(dataset, "rows", None), getattr(dataset, "episode_names", None)
    if rows is not None and names is not None:  # HDF5WindowDataset
        ks, n = np.unique(np.asarray(rows)[:, 0], return_counts=True) if len(rows) else ([], [])
        return {
            (dataset.episode_attrs[names[int(k)]]["task_name"], int(k)): int(c)
            for k, c in zip(ks, n, strict=True)
        }
    task, episode = getattr(dataset, "task", None), getattr(dataset, "episode", None)
    if task is None or episode is None or len(task) != len(dataset):
        return None
    return dict(Counter(zip(map(str, task), np.asarray(episode).ravel().tolist(), strict=True)))


def check_neighbours(
    ks: Iterable[int], splits: Mapping[str, Any], split_calibration: bool = False, data: Any = "the data"
) -> None:
    """Refuse a ``k`` larger than :func:`fewest_reference_windows` (``data``: the file, for the message)."""
    from rcnf_gym.errors import BadValueError

    fewest = fewest_reference_windows(splits, split_calibration)
    for k in ks:
        if fewest is not None and k > fewest:
            raise BadValueError(
                "--k", k, f"at most {fewest}, the fewest reference windows of a task in {data}"
            )

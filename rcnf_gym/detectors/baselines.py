"""Sanity baselines: a per-task Gaussian (Mahalanobis distance) and a per-task k-NN distance.

Both score one fixed feature vector of a window (:func:`window_features`):

- the last frame's points, flattened (``2N``): where the objects are now;
- the last frame's robot state (16): where the robot is now;
- the mean displacement of the points between consecutive frames (``2 (T-1)``): how the objects moved.

Features are standardised with the training windows' per-feature mean/std (all tasks together), then
each task gets its own model: :class:`MahalanobisDetector` the squared Mahalanobis distance to the
task's mean under a Ledoit-Wolf shrinkage covariance (sklearn), :class:`KNNDetector` the mean
Euclidean distance to the ``k`` nearest training windows of the task (:func:`knn_mean_distance`, an
exact search on a seeded subsample of at most ``max_reference`` windows). Thresholds are the
project's static per-task ones (:meth:`Detector.calibrate`). sklearn is imported when a Mahalanobis
detector is fitted.

>>> import numpy as np
>>> from rcnf_gym.data.windows import ArrayWindowDataset
>>> rng = np.random.default_rng(0)
>>> ds = ArrayWindowDataset(rng.normal(size=(40, 4, 3, 2)), rng.normal(size=(40, 4, 16)), ["a"] * 40)
>>> window_features(ds.get_batch([0, 1])).shape  # 2*3 + 16 + 2*(4-1)
(2, 28)
>>> far = {**ds.get_batch([0]), "points": ds.get_batch([0])["points"] + 10}
>>> det = KNNDetector(k=3).fit(ds)
>>> bool(det.score(far)[0] > det.score(ds.get_batch([0]))[0])
True
"""

from __future__ import annotations

from collections.abc import Mapping
from types import SimpleNamespace
from typing import Any, ClassVar

import numpy as np

from rcnf_gym.data.windows import WindowDataset, check_batch, iter_batches
from rcnf_gym.detectors.base import Detector


def as_numpy(x: Any) -> np.ndarray:
    """A float64 NumPy array of ``x`` (a torch tensor is detached and moved to the CPU first)."""
    if type(x).__module__.split(".")[0] == "torch":
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def window_features(batch: Mapping[str, Any]) -> np.ndarray:
    """``(B, 2N + 16 + 2(T-1))``: last frame's points, last robot state, per-frame mean point motion."""
    pts, rs = as_numpy(batch["points"]), as_numpy(batch["robot_state"])
    motion = np.diff(pts, axis=1).mean(axis=2)  # (B, T-1, 2)
    return np.concatenate([pts[:, -1].reshape(len(pts), -1), rs[:, -1], motion.reshape(len(pts), -1)], axis=1)


KNN_CHUNK = 256
"""Query rows a k-NN search takes at a time (bounds its ``(rows, reference)`` distance matrix)."""


def knn_mean_distance(
    queries: np.ndarray, reference: np.ndarray, k: int, reference_sq: np.ndarray | None = None
) -> np.ndarray:
    """``(B,)``: each query's mean Euclidean distance to its ``k`` nearest rows of ``reference``.

    An exact search: candidates by one matrix product (``|r|^2 - 2 q.r``, the ranking of the squared
    distances), then the ``k`` distances recomputed from the differences, so a query's result does
    not depend on the batch it comes in. At batch 1 it is several times faster than sklearn's
    ``NearestNeighbors`` (no input validation or thread pool per call); ``reference_sq`` (the rows'
    squared norms) may be passed precomputed.

    >>> ref = np.array([[0.0, 0.0], [3.0, 4.0], [6.0, 8.0]])
    >>> knn_mean_distance(np.array([[0.0, 0.0]]), ref, k=2).tolist()
    [2.5]
    """
    k = min(int(k), len(reference))
    if reference_sq is None:
        reference_sq = np.einsum("ij,ij->i", reference, reference)
    out = np.empty(len(queries))
    for start in range(0, len(queries), KNN_CHUNK):
        q = queries[start : start + KNN_CHUNK]
        ranking = reference_sq[None] - 2.0 * (q @ reference.T)
        nearest = np.argpartition(ranking, k - 1, axis=1)[:, :k]
        distance = np.sqrt(((reference[nearest] - q[:, None]) ** 2).sum(axis=-1))
        out[start : start + len(q)] = distance.mean(axis=1)
    return out


class FeatureBaseline(Detector):
    """Shared glue: features, standardisation, one model per task, checkpoints."""

    kind: ClassVar[str]
    params: ClassVar[tuple[str, ...]] = ()

    def __init__(self, seed: int = 0) -> None:
        super().__init__()
        self.seed = seed
        self.window: int | None = None
        self.num_points: int | None = None
        self.vocab: Any = None
        self.mean: np.ndarray | None = None
        self.std: np.ndarray | None = None
        self.models: dict[str, dict[str, np.ndarray]] = {}
        self._cache: dict[str, Any] = {}

    @property
    def config(self) -> SimpleNamespace:
        """``window``, ``num_points``, ``seed`` and the subclass's ``params``, as attributes."""
        params = {p: getattr(self, p) for p in self.params}
        return SimpleNamespace(window=self.window, num_points=self.num_points, seed=self.seed, **params)

    # -- features and per-task model, in the subclasses -----------------------------------------
    def features(self, batch: Mapping[str, Any]) -> np.ndarray:
        """The ``(B, D)`` feature vectors of a window batch (:func:`window_features`)."""
        return window_features(batch)

    def standardised(self, feats: np.ndarray) -> np.ndarray:
        """Features in the training windows' units (per-feature mean 0, std 1)."""
        return (feats - self.mean) / self.std

    def _check_window(self, length: int) -> None:
        """Refuse training windows of ``length`` frames that the features do not fit (none by default)."""

    def _fit_task(self, feats: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def _score_task(self, task: str, feats: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    # -- Detector interface -------------------------------------------------------------------
    def fit(self, train: WindowDataset, val: WindowDataset | None = None, **kw: Any) -> FeatureBaseline:
        """Standardise the training features and fit one model per task (``val`` is not needed)."""
        from rcnf_gym.detectors.rcnf.embedding import TaskVocabulary

        if kw:
            raise TypeError(f"{type(self).__name__}.fit takes no options; got {sorted(kw)}")
        if len(train) == 0:
            raise ValueError("the training set has no windows")
        first = np.shape(train[0]["points"])
        self._check_window(int(first[0]))
        self.window, self.num_points = int(first[0]), int(first[1])
        feats, tasks = [], []
        for batch in iter_batches(train, 1024):
            check_batch(batch, window=self.window, num_points=self.num_points)
            feats.append(self.features(batch))
            tasks += [str(t) for t in batch["task"]]
        f, t = np.concatenate(feats), np.asarray(tasks, dtype=object)
        self.mean, std = f.mean(axis=0), f.std(axis=0)
        self.std = np.where(std < 1e-6, 1.0, std)
        z = self.standardised(f)
        self.vocab = TaskVocabulary.build(train.tasks, getattr(train, "prompts", None), dim=2)
        rng = np.random.default_rng(self.seed)
        self.models = {}
        for key in self.vocab.keys:
            if not np.any(t == key):
                raise ValueError(f"task {key!r} is listed in train.tasks but has no training windows")
            self.models[key] = self._fit_task(z[t == key], rng)
        self._cache = {}
        return self

    def _require(self) -> None:
        if not self.models:
            raise RuntimeError(
                f"{type(self).__name__} is not fitted: call fit(train) or rcnf_gym.detectors.load(path)"
            )

    def resolve_task(self, task: str) -> str:
        self._require()
        return self.vocab.resolve(task)

    @property
    def tasks(self) -> list[str]:
        self._require()
        return list(self.vocab.keys)

    def score(self, batch: Mapping[str, Any]) -> np.ndarray:
        """Distance of each window's standardised feature to its task's training windows, ``(B,)``."""
        self._require()
        check_batch(batch, window=self.window, num_points=self.num_points)
        keys = [self.resolve_task(t) for t in batch["task"]]
        z = self.standardised(self.features(batch))
        out = np.empty(len(keys))
        for key in dict.fromkeys(keys):
            rows = np.array([k == key for k in keys])
            out[rows] = self._score_task(key, z[rows])
        return out

    # -- checkpoints ------------------------------------------------------------------------------
    def checkpoint(self) -> dict[str, Any]:
        import torch

        self._require()
        return {
            "config": vars(self.config),
            "state_dict": {
                k: {n: torch.from_numpy(np.ascontiguousarray(a)) for n, a in m.items()}
                for k, m in self.models.items()
            },  # fmt: skip
            "vocabulary": self.vocab.to_dict(),
            "normalization": {"feature_mean": self.mean.tolist(), "feature_std": self.std.tolist()},
        }

    @classmethod
    def from_checkpoint(cls, ckpt: Mapping[str, Any]) -> FeatureBaseline:
        from rcnf_gym.detectors.rcnf.embedding import TaskVocabulary

        cfg = dict(ckpt["config"])
        det = cls(seed=cfg.pop("seed"), **{p: cfg.pop(p) for p in cls.params})
        det.window, det.num_points = cfg.pop("window"), cfg.pop("num_points")
        if cfg:
            raise ValueError(
                f"{cls.__name__} config does not know {sorted(cfg)}; written by a newer rcnf-gym"
            )
        det.vocab = TaskVocabulary.from_dict(ckpt["vocabulary"])
        det.mean = np.asarray(ckpt["normalization"]["feature_mean"], dtype=np.float64)
        det.std = np.asarray(ckpt["normalization"]["feature_std"], dtype=np.float64)
        det.models = {k: {n: as_numpy(a) for n, a in m.items()} for k, m in ckpt["state_dict"].items()}
        det._cache = {}
        det._restore_common(ckpt)
        return det


class MahalanobisDetector(FeatureBaseline):
    """Squared Mahalanobis distance to the task's mean, Ledoit-Wolf shrinkage covariance."""

    kind = "mahalanobis"

    def _fit_task(self, feats: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
        from sklearn.covariance import LedoitWolf

        if len(feats) < 2:
            raise ValueError(f"a covariance needs at least 2 windows per task; got {len(feats)}")
        lw = LedoitWolf().fit(feats)
        return {"location": lw.location_, "precision": lw.precision_}

    def _score_task(self, task: str, feats: np.ndarray) -> np.ndarray:
        m = self.models[task]
        d = feats - m["location"]
        return np.einsum("bi,ij,bj->b", d, m["precision"], d)


class KNNDetector(FeatureBaseline):
    """Mean distance to the ``k`` nearest training windows of the task (exact search)."""

    kind = "knn"
    params = ("k", "max_reference")

    def __init__(self, k: int = 5, max_reference: int = 5000, seed: int = 0) -> None:
        super().__init__(seed)
        if k < 1 or max_reference < 1:
            raise ValueError(f"k and max_reference must be >= 1; got k={k}, max_reference={max_reference}")
        self.k, self.max_reference = int(k), int(max_reference)

    def _fit_task(self, feats: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
        if len(feats) > self.max_reference:
            feats = feats[np.sort(rng.choice(len(feats), self.max_reference, replace=False))]
        return {"reference": feats}

    def _score_task(self, task: str, feats: np.ndarray) -> np.ndarray:
        ref = self.models[task]["reference"]
        ref_sq = self._cache.get(task)
        if ref_sq is None:
            ref_sq = self._cache[task] = np.einsum("ij,ij->i", ref, ref)
        return knn_mean_distance(feats, ref, self.k, ref_sq)

"""One interface for every anomaly detector, and self-contained checkpoint files.

A detector fits on a :class:`~rcnf_gym.data.windows.WindowDataset`, scores window batches (one float
per window, higher = more anomalous), calibrates one threshold per task and saves itself to a single
file: ``torch.save`` of a dict with ``kind``, ``format_version``, ``config``, ``state_dict``,
``vocabulary``, ``normalization``, ``thresholds``, ``calibration`` and ``package_version``.
:func:`load` reads such a file and hands it to the detector class registered for its ``kind``.

Torch is imported only inside the functions that need it, so ``import rcnf_gym.detectors`` stays light.
"""

from __future__ import annotations

import abc
import importlib
import os
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, BinaryIO, ClassVar

import numpy as np

from rcnf_gym.data.windows import WindowDataset

FORMAT_VERSION = 1
"""Version of the checkpoint layout this code writes; files with a larger version are refused."""

REQUIRED_KEYS = ("kind", "format_version", "config", "state_dict")

_REGISTRY: dict[str, str] = {"rcnf": "rcnf_gym.detectors.rcnf.detector:RCNFDetector"}
_REGISTRY["faildetect"] = "rcnf_gym.detectors.faildetect.detector:FailDetectDetector"
_REGISTRY["mahalanobis"] = "rcnf_gym.detectors.baselines:MahalanobisDetector"
_REGISTRY["knn"] = "rcnf_gym.detectors.baselines:KNNDetector"
_REGISTRY["per_task"] = "rcnf_gym.detectors.per_task:PerTaskDetector"
_REGISTRY["state_referenced"] = "rcnf_gym.detectors.state_reference:StateReferencedDetector"
_REGISTRY["context"] = "rcnf_gym.detectors.context:ContextKNNDetector"


class CheckpointError(ValueError):
    """A file that is not a usable detector checkpoint (corrupt, truncated, wrong kind or version)."""


def register_detector(kind: str, target: str) -> None:
    """Make :func:`load` build ``kind`` checkpoints with ``target`` (``"module:Class"``, imported lazily)."""
    if ":" not in target:
        raise ValueError(f"target must look like 'package.module:Class'; got {target!r}")
    _REGISTRY[kind] = target


def detector_class(kind: str) -> type[Detector]:
    """The registered :class:`Detector` subclass of ``kind`` (imported on first use)."""
    if kind not in _REGISTRY:
        raise CheckpointError(f"unknown detector kind {kind!r}; known kinds: {sorted(_REGISTRY)}")
    module, _, name = _REGISTRY[kind].partition(":")
    return getattr(importlib.import_module(module), name)


def atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], Any]) -> Path:
    """``write(file)`` into a temporary file beside ``path``, then ``os.replace``: readers never see
    half a file, and a failed write leaves what was there."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes it owner-only
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> Path:
    """``torch.save`` to a temporary file beside ``path``, then ``os.replace`` (:func:`atomic_write`)."""
    import torch

    return atomic_write(path, lambda f: torch.save(obj, f))


def read_checkpoint(path: str | os.PathLike, kind: str | None = None) -> dict[str, Any]:
    """Read and check a checkpoint dict; ``kind`` (if given) must match the file's.

    Raises ``FileNotFoundError`` for a missing file and :class:`CheckpointError` for anything that is
    not a checkpoint this version can read.
    """
    import torch

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no detector checkpoint at {str(path)!r}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many types for damaged files
        raise CheckpointError(
            f"{str(path)!r} is not a readable detector checkpoint (corrupt or truncated?): {type(e).__name__}: {e}"
        ) from e
    return checked_checkpoint(ckpt, repr(str(path)), kind)


def checked_checkpoint(ckpt: Any, where: str, kind: str | None = None) -> dict[str, Any]:
    """``ckpt`` as a checkpoint dict this version can read (keys, format version, ``kind``), or a
    :class:`CheckpointError` that names ``where`` it came from."""
    if not isinstance(ckpt, Mapping) or any(k not in ckpt for k in REQUIRED_KEYS):
        have = sorted(ckpt) if isinstance(ckpt, Mapping) else type(ckpt).__name__
        raise CheckpointError(f"{where} is not a detector checkpoint: needs keys {REQUIRED_KEYS}; has {have}")
    refuse_newer(ckpt, FORMAT_VERSION, where, "checkpoint")
    if kind is not None and ckpt["kind"] != kind:
        raise CheckpointError(
            f"{where} is a {ckpt['kind']!r} checkpoint, not {kind!r}; use rcnf_gym.detectors.load(path)"
        )
    return dict(ckpt)


def stored_thresholds(path: str | os.PathLike) -> dict[str, float]:
    """The thresholds a detector file holds (a checkpoint, or an exported ``.onnx``), without
    building the detector: ``{}`` if it is not calibrated."""
    if Path(path).suffix == ".onnx":
        from rcnf_gym.detectors.onnx_detector import read_metadata

        thresholds = read_metadata(path).get("thresholds")
    else:
        thresholds = read_checkpoint(path).get("thresholds")
    return {str(k): float(v) for k, v in (thresholds or {}).items()}


def refuse_newer(entries: Mapping[str, Any], readable: int, where: str, what: str) -> None:
    """A :class:`CheckpointError` unless ``entries["format_version"]`` is an int this version reads
    (at most ``readable``); ``what`` names the layout (``"checkpoint"``, ``"export"``).

    >>> refuse_newer({"format_version": 1}, 1, "'m.pt'", "checkpoint")
    """
    version = entries["format_version"]
    if not isinstance(version, int) or version > readable:
        raise CheckpointError(
            f"{where} has {what} format_version {version!r}, newer than this rcnf-gym reads "
            f"({readable}); it was written by rcnf-gym {entries.get('package_version', '?')}: "
            "upgrade rcnf-gym"
        )


def calibration_mode(level: str, pooled: bool | None) -> bool:
    """Check ``calibrate``'s ``level``; ``pooled`` with its default (``None``: pooled).

    >>> calibration_mode("episode", None), calibration_mode("window", False)
    (True, False)
    """
    if level not in ("episode", "window"):
        raise ValueError(f"level={level!r}; expected 'episode' or 'window'")
    return True if pooled is None else bool(pooled)


def load(path: str | os.PathLike) -> Detector:
    """Load any detector checkpoint, dispatching on its ``kind``.

    A ``.onnx`` file written by ``rcnf-gym export`` loads as an
    :class:`~rcnf_gym.detectors.onnx_detector.ONNXDetector` (scored by ONNX Runtime).

    >>> load("no/such/model.pt")
    Traceback (most recent call last):
    ...
    FileNotFoundError: no detector checkpoint at 'no/such/model.pt'
    """
    if Path(path).suffix == ".onnx":
        from rcnf_gym.detectors.onnx_detector import load_onnx

        return load_onnx(path)
    ckpt = read_checkpoint(path)
    return detector_class(ckpt["kind"]).from_checkpoint(ckpt)


def from_bytes(data: bytes) -> Detector:
    """A detector from a checkpoint file's content (:meth:`Detector.to_bytes`, or the bytes of a
    ``model.pt``), checked as :func:`read_checkpoint` checks a file."""
    import io

    from rcnf_gym.detectors.onnx_detector import from_onnx_bytes, is_onnx_bytes

    if is_onnx_bytes(data):
        return from_onnx_bytes(data)
    import torch

    try:
        ckpt = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as e:
        raise CheckpointError(f"not a readable detector checkpoint: {type(e).__name__}: {e}") from e
    ckpt = checked_checkpoint(ckpt, "the checkpoint bytes")
    return detector_class(ckpt["kind"]).from_checkpoint(ckpt)


class Detector(abc.ABC):
    """Base class of every detector: fit, score, calibrate, threshold, save, load.

    Subclasses set ``kind`` and ``window``, implement :meth:`fit`, :meth:`score`, :meth:`checkpoint`
    (what goes in the file besides the common keys) and :meth:`from_checkpoint`.
    """

    kind: ClassVar[str]

    window: int | None = None
    """T, the frames of each window the detector scores: what every monitor keeps and pads
    (:func:`~rcnf_gym.monitoring.detector_window` reads it). Set it in the subclass: a class or
    instance attribute, or a property (RC-NF and FailDetect: their config's); ``None`` only until
    :meth:`fit` learns it from the data (the feature baselines)."""

    pad_start: ClassVar[bool] = False
    """Whether the detector trains and calibrates on windows padded at the episode start (frames
    before 0 repeat frame 0, what a monitor scores there) rather than on full windows only: a
    detector with a long window sets it, so that its thresholds cover an episode's first frames."""

    calibration_splits_apart: ClassVar[bool] = False
    """Whether :meth:`calibrate` keeps its two splits apart whatever ``pooled`` says (FailDetect's
    band: its centre from ``s1``, its width from ``s2``), so that each split needs windows of every
    task; a pooling calibration needs them in either split."""

    def __init__(self) -> None:
        self.thresholds: dict[str, float] = {}
        self.calibration: dict[str, Any] = {}

    @abc.abstractmethod
    def fit(self, train: WindowDataset, val: WindowDataset | None = None, **kw: Any) -> Detector:
        """Fit on normal windows (and report on ``val``); returns ``self``."""

    @abc.abstractmethod
    def score(self, batch: Mapping[str, Any]) -> np.ndarray:
        """Anomaly scores, float64 of shape ``(B,)``, higher = more anomalous."""

    @abc.abstractmethod
    def checkpoint(self) -> dict[str, Any]:
        """The detector's own checkpoint entries: at least ``config`` and ``state_dict``."""

    @classmethod
    @abc.abstractmethod
    def from_checkpoint(cls, ckpt: Mapping[str, Any]) -> Detector:
        """Rebuild a detector from a dict read by :func:`read_checkpoint`."""

    def resolve_task(self, task: str) -> str:
        """The task key for ``task`` (a key, or a prompt the detector knows); override to map prompts."""
        return task

    def score_dataset(self, dataset: WindowDataset, batch_size: int = 256) -> tuple[np.ndarray, list[str]]:
        """Scores of every window in ``dataset`` and their task keys."""
        scores, tasks, _ = self._score_windows(dataset, batch_size)
        return scores, tasks

    def _score_windows(
        self, dataset: WindowDataset, batch_size: int
    ) -> tuple[np.ndarray, list[str], list[str] | None]:
        """Scores, task keys and (when the windows carry one) episode ids, in dataset order."""
        from rcnf_gym.data.windows import iter_batches

        scores, tasks, episodes = [], [], []
        for batch in iter_batches(dataset, batch_size):
            scores.append(self.score(batch))
            tasks += [self.resolve_task(k) for k in batch["task"]]
            if episodes is not None and "episode" in batch:
                episodes += [str(e) for e in np.asarray(batch["episode"]).ravel()]
            else:
                episodes = None
        return (np.concatenate(scores) if scores else np.zeros(0)), tasks, episodes

    def calibrate(
        self,
        s1: WindowDataset,
        s2: WindowDataset,
        alpha: float = 0.05,
        batch_size: int = 256,
        level: str = "episode",
        pooled: bool | None = None,
    ) -> dict[str, float]:
        """Set ``self.thresholds`` to Upper_T = mu_T + Q_{1-alpha}(D_T) per task (see :mod:`.calibration`).

        ``level="episode"`` (the windows must carry ``episode``) bounds the share of normal episodes
        with any alarm by ``alpha``; ``level="window"`` the share of normal windows above threshold.

        ``pooled`` (the default): the deviations come from both splits, around both splits' mean.
        A static threshold does not depend on mu_T (mu + Q(D - mu) = Q(D)), so Eq. 7's split only
        withholds S1's episodes, and init states, from the quantile; pooling uses them.
        ``pooled=False`` is the paper's use: mu_T from ``s1``, the deviations from ``s2``.
        """
        from rcnf_gym.detectors.calibration import task_thresholds

        pooled = calibration_mode(level, pooled)
        sc1, t1, e1 = self._score_windows(s1, batch_size)
        sc2, t2, e2 = self._score_windows(s2, batch_size)
        if level == "window":
            episodes = None
        elif e2 is None or (pooled and e1 is None):
            raise ValueError(
                "level='episode' needs each calibration window's 'episode' id (HDF5WindowDataset and "
                "ArrayWindowDataset.from_episodes give it); pass level='window' to calibrate per window"
            )
        else:  # episode ids of the two splits kept apart
            episodes = ([f"s1/{e}" for e in e1] if pooled else []) + [f"s2/{e}" for e in e2]
        if pooled:
            sc1 = sc2 = np.concatenate([sc1, sc2])
            t1 = t2 = list(t1) + list(t2)
        self.thresholds = task_thresholds(sc1, t1, sc2, t2, alpha=alpha, episodes_s2=episodes)
        self.calibration = {
            "alpha": float(alpha),
            "level": level,
            "pooled": pooled,
            "n_s1": len(s1),
            "n_s2": len(s2),
        }
        if episodes is not None:
            self.calibration["n_episodes"] = len(set(episodes))
        return dict(self.thresholds)

    def threshold(self, task: str) -> float:
        """The calibrated threshold of ``task`` (key or known prompt)."""
        if not self.thresholds:
            raise RuntimeError(f"{type(self).__name__} has no thresholds yet: call calibrate(s1, s2) first")
        key = self.resolve_task(task)
        if key not in self.thresholds:
            raise KeyError(f"no threshold for task {task!r}; calibrated tasks: {sorted(self.thresholds)}")
        return self.thresholds[key]

    def full_checkpoint(self, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Everything :meth:`save` writes: the common keys and the detector's own entries."""
        from rcnf_gym import __version__

        return {
            **(extra or {}),
            "vocabulary": None,
            "normalization": None,
            **self.checkpoint(),
            "kind": self.kind,
            "format_version": FORMAT_VERSION,
            "thresholds": {str(k): float(v) for k, v in self.thresholds.items()},
            "calibration": dict(self.calibration),
            "package_version": __version__,
        }

    def save(self, path: str | os.PathLike, extra: Mapping[str, Any] | None = None) -> Path:
        """Write the detector to one self-contained checkpoint file, atomically (``extra``: more entries)."""
        return atomic_torch_save(self.full_checkpoint(extra), path)

    def to_bytes(self) -> bytes:
        """The checkpoint file's content, in memory (what :func:`from_bytes` reads): how a detector
        travels to worker processes and cluster nodes."""
        import io

        import torch

        buffer = io.BytesIO()
        torch.save(self.full_checkpoint(), buffer)
        return buffer.getvalue()

    @classmethod
    def load(cls, path: str | os.PathLike) -> Detector:
        """Load a checkpoint of this detector's kind (use :func:`load` for any kind)."""
        return cls.from_checkpoint(read_checkpoint(path, kind=cls.kind))

    def _restore_common(self, ckpt: Mapping[str, Any]) -> None:
        self.thresholds = {str(k): float(v) for k, v in (ckpt.get("thresholds") or {}).items()}
        self.calibration = dict(ckpt.get("calibration") or {})

"""``ONNXDetector``: an exported detector (:mod:`~rcnf_gym.detectors.export`) scored by ONNX Runtime.

:func:`rcnf_gym.detectors.load` returns one for a ``.onnx`` file written by ``rcnf-gym export``. It
is a :class:`~rcnf_gym.detectors.base.Detector` like the one it was exported from: the same
``kind``, ``window``, tasks, thresholds and calibration (FailDetect's functional band included, so
:func:`~rcnf_gym.monitoring.threshold_at` gives the band's level), so monitors, ``evaluate`` and
calibration use it unchanged; it scores with ONNX Runtime on the CPU and needs neither torch nor
the training code. It cannot be trained: train the PyTorch detector and export it again.
``onnxruntime`` comes with the ``deploy`` extra (``pip install 'rcnf-gym[deploy]'``).

>>> load_onnx("no/such/model.onnx")
Traceback (most recent call last):
...
FileNotFoundError: no exported detector at 'no/such/model.onnx'
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rcnf_gym._optional import require
from rcnf_gym.data.windows import WindowDataset, check_batch
from rcnf_gym.detectors.base import CheckpointError, Detector, atomic_write, refuse_newer
from rcnf_gym.detectors.faildetect.band_calibration import BandCalibrated
from rcnf_gym.detectors.rcnf.embedding import TaskVocabulary

METADATA_KEY = "rcnf_gym"
"""The ONNX metadata entry that makes a file an rcnf-gym detector export (JSON)."""
EXPORT_FORMAT_VERSION = 1
"""Version of the metadata layout; a file with a larger one is refused."""
MAX_OPSET = 20
"""The newest standard ONNX opset this version reads (the one it writes)."""
CPU_PROVIDERS = ("CPUExecutionProvider",)
REQUIRED_META = ("format_version", "kind", "window", "num_points", "vocabulary", "thresholds")


def ort_session(model: bytes, threads: int = 1, providers: Sequence[str] = CPU_PROVIDERS) -> Any:
    """An ONNX Runtime session of ``model`` on ``threads`` intra-op threads (1: a monitor's
    batch-1 case, where a thread pool costs more than it gives), all graph optimisations on."""
    ort = require("onnxruntime", extra="deploy", what="scoring with ONNX Runtime")
    options = ort.SessionOptions()
    options.intra_op_num_threads = int(threads)
    options.inter_op_num_threads = 1
    options.log_severity_level = 3  # errors only: not the optimiser's notes on every load
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(model, options, providers=list(providers))


def _metadata(model_bytes: bytes, where: str) -> dict[str, Any]:
    """The checked rcnf-gym metadata of a serialised ONNX model, or a :class:`CheckpointError`."""
    onnx = require("onnx", extra="deploy", what="reading an exported detector")
    try:
        model = onnx.load_from_string(model_bytes)
    except Exception as e:
        raise CheckpointError(
            f"{where} is not a readable ONNX file (corrupt or truncated?): {type(e).__name__}: {e}"
        ) from e
    props = {p.key: p.value for p in model.metadata_props}
    if METADATA_KEY not in props:
        raise CheckpointError(
            f"{where} is an ONNX model but not an rcnf-gym detector export (no {METADATA_KEY!r} "
            "metadata); write one with `rcnf-gym export --detector RUN --format onnx --out FILE.onnx`"
        )
    try:
        meta = json.loads(props[METADATA_KEY])
    except json.JSONDecodeError as e:
        raise CheckpointError(f"{where}: its {METADATA_KEY!r} metadata is not valid JSON ({e})") from e
    missing = [k for k in REQUIRED_META if k not in meta] if isinstance(meta, dict) else list(REQUIRED_META)
    if missing:
        raise CheckpointError(f"{where}: its {METADATA_KEY!r} metadata lacks {missing}")
    refuse_newer(meta, EXPORT_FORMAT_VERSION, where, "export")
    opsets = {o.domain or "ai.onnx": o.version for o in model.opset_import}
    opset = opsets.get("ai.onnx", 0)
    if opset > MAX_OPSET:
        raise CheckpointError(
            f"{where} uses ONNX opset {opset}; this rcnf-gym reads opsets up to {MAX_OPSET} "
            f"(it writes {MAX_OPSET}): export the detector again with this version"
        )
    return meta


class ONNXDetector(Detector):
    """A detector exported to ONNX, scored by ONNX Runtime (see the module docs)."""

    kind = "onnx"  # replaced per instance by the exported detector's kind

    def __init__(
        self,
        model_bytes: bytes,
        where: str = "the ONNX model",
        threads: int = 1,
        meta: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        meta = dict(meta) if meta is not None else _metadata(model_bytes, where)  # checked once
        self.model_bytes, self.meta, self.where = model_bytes, meta, where
        self.kind = str(meta["kind"])  # type: ignore[misc]
        self.window = int(meta["window"])
        self.num_points = int(meta["num_points"])
        self.vocab = TaskVocabulary.from_dict(meta["vocabulary"])
        self.thresholds = {str(k): float(v) for k, v in meta["thresholds"].items()}
        self.calibration = dict(meta.get("calibration") or {})
        try:
            self.session = ort_session(model_bytes, threads=threads)
        except Exception as e:
            if type(e).__module__.startswith("rcnf_gym"):
                raise
            raise CheckpointError(f"ONNX Runtime cannot load {where}: {type(e).__name__}: {e}") from e
        self.input_names = [i.name for i in self.session.get_inputs()]

    # -- Detector interface -------------------------------------------------------------------
    def fit(self, train: WindowDataset, val: WindowDataset | None = None, **kw: Any) -> ONNXDetector:
        raise TypeError(
            f"{self.where} is an exported {self.kind!r} detector, which scores only: train the PyTorch "
            "detector (`rcnf-gym train`) and export it again"
        )

    def score(self, batch: Mapping[str, Any]) -> np.ndarray:
        """The exported detector's score of each window, float64 ``(B,)``; higher = more anomalous."""
        check_batch(batch, window=self.window, num_points=self.num_points)
        feed = {
            "points": np.asarray(batch["points"], dtype=np.float32),
            "robot_state": np.asarray(batch["robot_state"], dtype=np.float32),
            "task": np.asarray([self.vocab.index(t) for t in batch["task"]], dtype=np.int64),
        }
        out = self.session.run(None, {name: feed[name] for name in self.input_names})[0]
        return np.asarray(out, dtype=np.float64).reshape(-1)

    def resolve_task(self, task: str) -> str:
        return self.vocab.resolve(task)

    @property
    def tasks(self) -> list[str]:
        """Task keys this detector knows."""
        return list(self.vocab.keys)

    # -- files ----------------------------------------------------------------------------------
    def to_bytes(self) -> bytes:
        """The ONNX file's content, with the current thresholds and calibration in its metadata."""
        meta = {
            **self.meta,
            "thresholds": {str(k): float(v) for k, v in self.thresholds.items()},
            "calibration": jsonable(self.calibration),
        }
        if meta == self.meta:
            return self.model_bytes
        onnx = require("onnx", extra="deploy", what="writing an exported detector")
        model = onnx.load_from_string(self.model_bytes)
        for prop in model.metadata_props:
            if prop.key == METADATA_KEY:
                prop.value = json.dumps(meta)
        return model.SerializeToString()

    def save(self, path: str | os.PathLike, extra: Mapping[str, Any] | None = None) -> Path:
        """Write the ONNX file (atomically), with the current thresholds and calibration."""
        from rcnf_gym.errors import BadValueError

        if extra:
            raise TypeError(f"an exported detector's file takes no extra entries; got {sorted(extra)}")
        if Path(path).suffix != ".onnx":
            raise BadValueError("path", str(path), "an .onnx file (an exported detector saves as ONNX)")
        data = self.to_bytes()
        return atomic_write(path, lambda f: f.write(data))

    def checkpoint(self) -> dict[str, Any]:
        """What identifies the export (its settings and a hash of its graph, as evaluate's score
        cache fingerprints detectors), not a PyTorch checkpoint: :meth:`save` writes the ONNX file."""
        import hashlib

        onnx = require("onnx", extra="deploy", what="reading an exported detector")
        graph = onnx.load_from_string(self.model_bytes).graph.SerializeToString()
        skip = ("thresholds", "calibration")
        return {
            "config": {k: v for k, v in self.meta.items() if k not in skip},
            "state_dict": {},
            "graph_sha1": hashlib.sha1(graph).hexdigest(),
        }

    @classmethod
    def from_checkpoint(cls, ckpt: Mapping[str, Any]) -> Detector:
        raise TypeError("an exported detector loads from its ONNX file: rcnf_gym.detectors.load(path)")

    @classmethod
    def load(cls, path: str | os.PathLike) -> ONNXDetector:
        return load_onnx(path)


class ONNXBandDetector(BandCalibrated, ONNXDetector):
    """An exported FailDetect detector: FailDetect's functional band as its calibration
    (``calibrate``, ``band``, ``threshold_at``), as the PyTorch detector has it."""


def jsonable(value: Any) -> Any:
    """``value`` with NumPy arrays and scalars as lists and numbers (for JSON metadata).

    >>> jsonable({"a": np.arange(2), "b": np.float32(0.5)})
    {'a': [0, 1], 'b': 0.5}
    """
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def from_onnx_bytes(data: bytes, where: str = "the ONNX model", threads: int = 1) -> ONNXDetector:
    """The exported detector in ``data`` (an ONNX file's content)."""
    meta = _metadata(data, where)
    cls = ONNXBandDetector if meta["kind"] == "faildetect" else ONNXDetector
    return cls(data, where, threads=threads, meta=meta)


def read_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """The checked rcnf-gym metadata of an exported detector's file (no ONNX Runtime session)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no exported detector at {str(path)!r}")
    return _metadata(path.read_bytes(), repr(str(path)))


def load_onnx(path: str | os.PathLike, threads: int = 1) -> ONNXDetector:
    """Load an exported detector (``rcnf-gym export``) from ``path``; ``threads``: ONNX Runtime's
    intra-op threads (1 suits a monitor's batch-1 calls)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no exported detector at {str(path)!r}")
    return from_onnx_bytes(path.read_bytes(), repr(str(path)), threads=threads)


def is_onnx_bytes(data: bytes) -> bool:
    """Whether ``data`` looks like an ONNX file rather than a torch checkpoint (a zip or a pickle)."""
    return data[:1] == b"\x08"  # a ModelProto's first field; torch writes a zip (PK) or a pickle (0x80)

"""Anomaly detectors behind one interface (:class:`Detector`), their checkpoints and calibration.

``rcnf_gym.detectors.load(path)`` reads any detector checkpoint, or an exported ``.onnx`` file
(``export_onnx(detector, path)``, what ``rcnf-gym export`` writes: an :class:`ONNXDetector`);
``train_detector(kind, data, out)`` trains, calibrates and saves one of any kind (what
``rcnf-gym train`` runs). Importing this package
does not import torch; the detector modules (e.g. ``rcnf_gym.detectors.rcnf``) load it when used.
"""

from rcnf_gym._lazy import lazy_exports
from rcnf_gym.detectors.base import (
    FORMAT_VERSION,
    CheckpointError,
    Detector,
    load,
    read_checkpoint,
    register_detector,
)

_LAZY = {name: "training" for name in ("train_detector", "TrainOptions", "CalibrationOptions")}
_LAZY |= {"export_onnx": "export", "ONNXDetector": "onnx_detector"}

__all__ = [
    "FORMAT_VERSION",
    "CheckpointError",
    "Detector",
    "load",
    "read_checkpoint",
    "register_detector",
    *_LAZY,
]

__getattr__, __dir__ = lazy_exports("rcnf_gym.detectors", _LAZY, globals())

"""Anomaly detectors behind one interface (:class:`Detector`), their checkpoints and calibration.

``rcnf_gym.detectors.load(path)`` reads any detector checkpoint. Importing this package does not
import torch; the detector modules (e.g. ``rcnf_gym.detectors.rcnf``) load it when used.
"""

from rcnf_gym.detectors.base import (
    FORMAT_VERSION,
    CheckpointError,
    Detector,
    load,
    read_checkpoint,
    register_detector,
)

__all__ = ["FORMAT_VERSION", "CheckpointError", "Detector", "load", "read_checkpoint", "register_detector"]

"""RC-NF: the robot-conditioned normalizing flow (paper Sec. 3), its trainer and its detector.

Names load lazily (``from rcnf_gym.detectors.rcnf import RCNFDetector`` imports torch then), so that
``rcnf_gym.detectors.rcnf.config`` can be imported by the command line without torch.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "RCNFConfig": "config",
    "ABLATIONS": "config",
    "RCNF": "flow",
    "RCNFDetector": "detector",
    "TaskVocabulary": "embedding",
    "sphere_points": "embedding",
    "BalancedHardSampler": "sampler",
    "balanced_hard_weights": "sampler",
    "TrainConfig": "train",
    "fit_rcnf": "train",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)

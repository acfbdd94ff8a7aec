"""FailDetect (Xu et al., RSS 2025) as its official code does it: logpZO flow matching on the window.

Names load lazily (``from rcnf_gym.detectors.faildetect import FailDetectDetector`` imports torch then),
so that importing the package, its config or its band stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "FailDetectConfig": "config",
    "FailDetectDetector": "detector",
    "FailDetectTrainConfig": "train",
    "FunctionalBand": "band",
    "fit_band": "band",
    "task_bands": "band",
    "ConditionalUnet1D": "unet",
    "LogpZO": "model",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)

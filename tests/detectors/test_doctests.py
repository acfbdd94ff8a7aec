"""The examples in the docstrings of the detector and window modules run and give what they show."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "rcnf_gym.data.windows",
    "rcnf_gym.detectors.base",
    "rcnf_gym.detectors.calibration",
    "rcnf_gym.detectors.rcnf.cli",
    "rcnf_gym.detectors.rcnf.config",
    "rcnf_gym.detectors.rcnf.detector",
    "rcnf_gym.detectors.rcnf.embedding",
    "rcnf_gym.detectors.rcnf.flow",
    "rcnf_gym.detectors.rcnf.sampler",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0

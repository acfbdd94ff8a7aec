"""Fixtures of the CLI tests: small episode files in the HDF5 layout (no simulator), detectors
fitted on them in a second, and the toy window data of the detector tests."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
from episode_files import write_benchmark, write_demos

_spec = importlib.util.spec_from_file_location(
    "_detector_toys", Path(__file__).parents[1] / "detectors" / "conftest.py"
)
_toys = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_toys)
make_toy_episodes = _toys.make_toy_episodes  # the detector tests' fixtures, shared
toy_windows = _toys.toy_windows


@pytest.fixture
def demos(tmp_path):
    return write_demos(tmp_path / "demos.h5")


@pytest.fixture
def bench(tmp_path):
    return write_benchmark(tmp_path / "bench.h5")

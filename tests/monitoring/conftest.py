"""Fixtures of the monitoring contract tests: tiny trained detectors of every kind, two recorded
episodes and the env that replays them (see ``tests/support/monitoring_contract.py``)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from monitoring_contract import KINDS, Replay, build, toy_episode, toy_windows


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One torch (and BLAS) thread: on a busy 2-core machine more make these tiny models far slower."""
    from threadpoolctl import threadpool_limits

    old = torch.get_num_threads()
    torch.set_num_threads(1)
    with threadpool_limits(1):
        yield
    torch.set_num_threads(old)


@pytest.fixture(scope="session")
def detectors():
    """Every detector kind, trained and calibrated on the toy tasks (shared: do not modify them)."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny models: one thread is much faster on a busy 2-core machine
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # few calibration values: the largest is used
            train, s1, s2 = toy_windows(4, 0), toy_windows(2, 1, 100), toy_windows(2, 2, 200)
            return {kind: build(kind, train, s1, s2) for kind in KINDS}
    finally:
        torch.set_num_threads(old)


@pytest.fixture(scope="session")
def episodes():
    """Two recorded episodes: task_up with an anomaly from frame 25, task_right normal."""
    rng = np.random.default_rng(42)
    return [toy_episode("task_up", rng, jump_at=25), toy_episode("task_right", rng)]


@pytest.fixture
def replay():
    """``Replay`` (the class)."""
    return Replay

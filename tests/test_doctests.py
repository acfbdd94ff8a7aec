"""The examples in the public modules' docstrings run and give what they show."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "rcnf_gym.envs.tasks",
    "rcnf_gym.envs.camera",
    "rcnf_gym.envs.points",
    "rcnf_gym.data.episodes",
    "rcnf_gym.data.collect",
    "rcnf_gym.data.jobs",
    "rcnf_gym.data.parts",
    "rcnf_gym._workers",
    "rcnf_gym.constants",
    "rcnf_gym.data.benchmark",
    "rcnf_gym.data.stats",
    "rcnf_gym.data.verification",
    "rcnf_gym.eval.metrics",
    "rcnf_gym.eval.offline",
    "rcnf_gym.eval.evaluate",
    "rcnf_gym.eval.reference_grid",
    "rcnf_gym.eval.failure_prediction",
    "rcnf_gym.eval",
    "rcnf_gym.eval.live",
    "rcnf_gym.eval.live.envs",
    "rcnf_gym.eval.live.episodes",
    "rcnf_gym.eval.live.runner",
    "rcnf_gym.eval.live.parallel",
    "rcnf_gym.monitoring",
    "rcnf_gym.eval.backends",
    "rcnf_gym.anomalies.base",
    "rcnf_gym.anomalies.registry",
    "rcnf_gym.anomalies.gripper_open",
    "rcnf_gym.anomalies.slippage",
    "rcnf_gym.anomalies.misplace",
    "rcnf_gym.anomalies.freeze",
    "rcnf_gym.anomalies.push",
    "rcnf_gym.anomalies.relocate",
    "rcnf_gym.anomalies.fixture_change",
    "rcnf_gym.anomalies.spatial_misalignment",
    "rcnf_gym.envs.adapter",
    "rcnf_gym.envs.checks",
    "rcnf_gym.envs.fetch_env",
    "rcnf_gym.envs.base",
    "rcnf_gym.envs.gl_guard",
    "rcnf_gym.envs",
    "rcnf_gym.data",
    "rcnf_gym._optional",
    "rcnf_gym._lazy",
    "rcnf_gym.wrappers.anomaly_injection",
    "rcnf_gym.wrappers.sb3",
    "rcnf_gym.experts.primitives",
    "rcnf_gym.data.windows",
    "rcnf_gym.detectors.base",
    "rcnf_gym.detectors.calibration",
    "rcnf_gym.detectors.per_task",
    "rcnf_gym.detectors.state_reference",
    "rcnf_gym.cli",
    "rcnf_gym.cli.app",
    "rcnf_gym.cli.common",
    "rcnf_gym.cli.data",
    "rcnf_gym.cli.train",
    "rcnf_gym.cli.evaluate",
    "rcnf_gym.cli.demo",
    "rcnf_gym.cli.experiments",
    "rcnf_gym.experiments",
    "rcnf_gym.experiments.schema",
    "rcnf_gym.experiments.plan",
    "rcnf_gym.experiments.runner",
    "rcnf_gym.experiments.selection",
    "rcnf_gym.errors",
    "rcnf_gym.detectors.training",
    "rcnf_gym.detectors.rcnf.config",
    "rcnf_gym.detectors.rcnf.detector",
    "rcnf_gym.detectors.rcnf.embedding",
    "rcnf_gym.detectors.rcnf.flow",
    "rcnf_gym.detectors.rcnf.sampler",
    "rcnf_gym.detectors.rcnf.point_pool",
    "rcnf_gym.detectors.rcnf.pool_kernel",
    "rcnf_gym.detectors.rcnf.inference",
    "rcnf_gym.detectors.rcnf.native",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0

"""Each package exports its public names, they resolve, and importing the packages stays light."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

PACKAGES = ["rcnf_gym", "rcnf_gym.envs", "rcnf_gym.data", "rcnf_gym.detectors", "rcnf_gym.anomalies"]


@pytest.mark.parametrize("package", PACKAGES)
def test_every_exported_name_resolves(package):
    module = importlib.import_module(package)
    assert module.__all__, f"{package} exports nothing"
    missing = [name for name in module.__all__ if getattr(module, name, None) is None]
    assert not missing
    assert set(module.__all__) <= set(dir(module))


def test_the_data_package_gives_the_collect_function_and_the_module_stays_importable():
    import rcnf_gym.data as data
    from rcnf_gym.data import EpisodeJob, collect, demo_jobs

    assert callable(collect) and collect.__name__ == "collect" and data.collect is collect
    module = importlib.import_module("rcnf_gym.data.collect")
    assert module.collect is collect and module.EpisodeJob is EpisodeJob is data.EpisodeJob
    assert demo_jobs([5], 2) == data.demo_jobs([5], 2)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        data.nope  # noqa: B018


def test_constants_are_the_defaults_everywhere():
    from rcnf_gym import HORIZON, NUM_POINTS, WINDOW
    from rcnf_gym.data.collect import MAX_STEPS
    from rcnf_gym.data.windows import DEFAULT_NUM_POINTS, DEFAULT_WINDOW
    from rcnf_gym.envs.registration import MAX_EPISODE_STEPS
    from rcnf_gym.envs.tasks import LIBERO10_TASKS

    assert MAX_STEPS == MAX_EPISODE_STEPS == HORIZON == 520
    assert {t.max_steps for t in LIBERO10_TASKS} == {HORIZON}
    assert (DEFAULT_WINDOW, DEFAULT_NUM_POINTS) == (WINDOW, NUM_POINTS) == (12, 64)


def test_importing_the_packages_loads_no_simulator_or_torch():
    code = (
        "import sys, rcnf_gym, rcnf_gym.envs, rcnf_gym.data, rcnf_gym.detectors, rcnf_gym.anomalies\n"
        "print(sorted(m for m in ('torch', 'mujoco', 'robosuite', 'h5py', 'gymnasium_robotics') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr

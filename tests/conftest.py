"""Shared fixtures: real LIBERO scenes are expensive (~7 s, ~2 GB each), so tests share them."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

BOOK_TASK = 5  # the paper's running example (and the spatial-misalignment task)


@pytest.fixture(scope="session")
def book_env():
    from rcnf_gym.envs.libero_env import LiberoEnv

    env = LiberoEnv(task=BOOK_TASK, render_mode="rgb_array")
    yield env
    env.close()


@pytest.fixture(scope="session")
def microwave_env():
    """Task 9 (mug into the microwave, close it): the scene of the fixture-change tests."""
    from rcnf_gym.envs.libero_env import LiberoEnv

    env = LiberoEnv(task=9)
    yield env
    env.close()


@pytest.fixture(scope="session")
def book_seg_env():
    from rcnf_gym.envs.libero_env import LiberoEnv

    env = LiberoEnv(task=BOOK_TASK, point_source="segmentation")
    yield env
    env.close()

"""Toy window data for detector tests: small, fast, and with tasks a detector can tell apart."""

from __future__ import annotations

import numpy as np
import pytest

from rcnf_gym.data.windows import ArrayWindowDataset


def toy_episodes(
    tasks: dict[str, float], n_episodes: int, length: int, num_points: int, seed: int
) -> list[dict]:
    """Point clouds that move along a task-specific direction (angle in radians) at a steady speed,
    with a robot state (eef position 3 of the 16 numbers) that follows the cloud's centre."""
    rng = np.random.default_rng(seed)
    episodes = []
    base = rng.uniform(-0.3, 0.3, size=(num_points, 2))
    for _ in range(n_episodes):
        for task, angle in tasks.items():
            direction = np.array([np.cos(angle), np.sin(angle)])
            t = np.arange(length)[:, None, None]
            start = rng.uniform(-0.2, 0.2, size=2)
            pts = (
                base[None] * 0.5 + start + 0.04 * t * direction + rng.normal(0, 0.01, (length, num_points, 2))
            )
            state = rng.normal(0, 0.01, (length, 16))
            state[:, 9:11] += pts.mean(axis=1)
            state[:, 11] = 0.04 * np.arange(length)
            episodes.append({"points": pts, "robot_state": state, "task": task, "episode": len(episodes)})
    return episodes


@pytest.fixture
def make_toy_episodes():
    """:func:`toy_episodes` as a fixture (test modules cannot import conftest)."""
    return toy_episodes


@pytest.fixture
def toy_windows():
    """``make(window, num_points, n_episodes=..., seed=...) -> ArrayWindowDataset`` of two tasks."""

    def make(window: int = 6, num_points: int = 8, n_episodes: int = 6, length: int = 16, seed: int = 0):
        eps = toy_episodes({"task_right": 0.0, "task_up": np.pi / 2}, n_episodes, length, num_points, seed)
        prompts = {"task_right": "move the objects right", "task_up": "move the objects up"}
        return ArrayWindowDataset.from_episodes(eps, window=window, prompts=prompts)

    return make


TINY = dict(window=6, num_points=8, flow_steps=2, hidden=16, heads=2)


@pytest.fixture(scope="session")
def tiny_data():
    """The two toy tasks in windows of T=6, N=8 (shared: do not modify it)."""
    eps = toy_episodes({"task_right": 0.0, "task_up": np.pi / 2}, 4, 16, TINY["num_points"], seed=0)
    prompts = {"task_right": "move the objects right", "task_up": "move the objects up"}
    return ArrayWindowDataset.from_episodes(eps, window=TINY["window"], prompts=prompts)


@pytest.fixture(scope="session")
def tiny_detector(tiny_data):
    """An RCNFDetector trained for 2 epochs on ``tiny_data`` (shared: restore what a test changes)."""
    from rcnf_gym.detectors.rcnf.detector import RCNFDetector

    return RCNFDetector(**TINY).fit(tiny_data, epochs=2, batch_size=32, progress=False)

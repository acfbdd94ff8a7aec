"""Stand-ins for monitor tests: a LIBERO-shaped env and a trivially separable detector.

On the test path through ``pythonpath`` in ``pyproject.toml`` (``from monitor_standins import ...``),
so spawned sub-env processes (``AsyncVectorEnv``, SB3's ``SubprocVecEnv``) can import them too.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from rcnf_gym.wrappers import RCNFMonitorWrapper


def libero_like_observation_space(num_points: int) -> gym.spaces.Dict:
    """The observation space of a LiberoEnv with ``num_points`` points: ``points`` and ``robot_state``."""
    return gym.spaces.Dict(
        {
            "points": gym.spaces.Box(-1, 1, (num_points, 2), np.float32),
            "robot_state": gym.spaces.Box(-np.inf, np.inf, (16,), np.float32),
        }
    )


class Jump(gym.Env):
    """Points sit still, then jump by 0.5 at frame ``jump_at``; episodes end after ``length`` steps.

    LIBERO-shaped: ``points`` (N, 2), ``robot_state`` (16,) holding the frame number, info
    ``task_name`` and ``is_success`` (True from frame ``success_at`` on; never if None).
    """

    observation_space = libero_like_observation_space(4)
    action_space = gym.spaces.Box(-1, 1, (7,), np.float32)

    def __init__(self, jump_at=6, length=10, task="TASK_A", success_at=None):
        self.jump_at, self.length, self.task, self.success_at = jump_at, length, task, success_at

    def _obs(self):
        shift = 0.5 if self.t >= self.jump_at else 0.0
        return {
            "points": np.full((4, 2), -0.2 + shift, np.float32),
            "robot_state": np.full(16, self.t, np.float32),
        }

    def _info(self):
        return {
            "task_name": self.task,
            "is_success": self.success_at is not None and self.t >= self.success_at,
        }

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), self._info()

    def step(self, action):
        self.t += 1
        return self._obs(), 0.0, False, self.t >= self.length, self._info()


class StepDetector:
    """Score = the biggest frame-to-frame change of ``key`` (``points`` by default) in the window,
    times 10 (trivially separable); ``window`` overrides the class's T = 4."""

    window = 4

    def __init__(self, window: int | None = None, key: str = "points"):
        if window is not None:
            self.window = window
        self.key = key
        self.calls = []

    def score(self, batch):
        self.calls.append(batch)
        x = np.asarray(batch[self.key])
        return np.abs(np.diff(x, axis=1)).reshape(len(x), -1).max(axis=1) * 10.0

    def threshold(self, task):
        return {"TASK_A": 1.0, "TASK_B": 2.0}[task]


def monitored_jump(jump_at: int = 3, max_episode_steps: int = 5) -> gym.Env:
    """``Jump`` behind a short ``TimeLimit`` and the monitor: an importable factory for sub-envs."""
    env = gym.wrappers.TimeLimit(Jump(jump_at=jump_at, length=10**6), max_episode_steps=max_episode_steps)
    return RCNFMonitorWrapper(env, StepDetector())


def timed_jump(jump_at: int = 3, max_episode_steps: int = 5, task: str = "TASK_A") -> gym.Env:
    """``Jump`` behind a short ``TimeLimit``, unmonitored: an importable factory for sub-envs of a
    VecEnv that a vector-level monitor wraps."""
    return gym.wrappers.TimeLimit(
        Jump(jump_at=jump_at, length=10**6, task=task), max_episode_steps=max_episode_steps
    )


class FailingDetector:
    """A detector whose every score raises (importable, so a scoring process can unpickle it)."""

    window = 2

    def score(self, batch):
        raise ValueError("bad window")

    def threshold(self, task):
        return 1.0


def async_monitored_jump() -> gym.Env:
    """``Jump`` under an asynchronous monitor: a factory for a sub-env that must refuse it."""
    return RCNFMonitorWrapper(Jump(), StepDetector(), asynchronous=True)

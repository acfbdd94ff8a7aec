"""Small benchmark files, a briefly trained RC-NF and a cheap live env for backend tests.

On the test path (``pythonpath`` in ``pyproject.toml``); Ray workers and spawned processes import
it too (the tests put ``tests/support`` on their ``PYTHONPATH``), so the factories here travel by
reference.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from fake_episodes import fake_episode
from monitor_standins import Jump

from rcnf_gym.data.episodes import write_episode_file
from rcnf_gym.data.windows import ArrayWindowDataset
from rcnf_gym.wrappers import AnomalyInjectionWrapper

TASKS = ("TASK_A", "TASK_B")
SIZES = dict(window=6, num_points=64, flow_steps=2, hidden=8, heads=2)


def write_benchmark(path, n: int = 8, length: int = 40) -> list[str]:
    """``n`` episodes over two tasks, every other one with its points jumping away from frame 20
    (slippage from then on); returns the episode names in file order."""
    episodes = []
    for k in range(n):
        ep = fake_episode(length, task=TASKS[k % 2], seed=k, split="test", init_state_id=40 + k)
        if (k // 2) % 2:
            ep["points"][length // 2 :] += 2.0
            ep["anomaly_label"] = (np.arange(length) >= length // 2).astype(np.int8)
            ep["attrs"].update(anomaly_type="slippage", t_anomaly=length // 2, anomaly_params={"k": k})
        episodes.append((f"ep{k:02d}", ep))
    write_episode_file(path, episodes, {"benchmark": "LIBERO-Anomaly-10"})
    return sorted(name for name, _ in episodes)


def small_rcnf(seed: int = 0, num_points: int = 64, window: int = 6, tasks=TASKS):
    """A real RC-NF, trained for one epoch on normal fake episodes, thresholds at the 90th
    percentile of its training scores (some alarms, not everywhere)."""
    from rcnf_gym.detectors.rcnf.detector import RCNFDetector

    rng = np.random.default_rng(100 + seed)
    train = [
        {
            "points": rng.uniform(-1, 1, (30, num_points, 2)).astype(np.float32),
            "robot_state": rng.normal(size=(30, 16)).astype(np.float32),
            "task": tasks[k % len(tasks)],
        }
        for k in range(4)
    ]
    windows = ArrayWindowDataset.from_episodes(train, window=window)
    sizes = {**SIZES, "window": window, "num_points": num_points}
    det = RCNFDetector(**sizes).fit(windows, epochs=1, batch_size=32, progress=False, seed=seed)
    scores, keys = det.score_dataset(windows)
    keys = np.asarray(keys)
    det.thresholds = {t: float(np.quantile(scores[keys == t], 0.9)) for t in tasks}
    return det


class CountingPolicy:
    """Zero actions; ``done`` after ``done_after`` calls, like an expert's."""

    phase = "counting"

    def __init__(self, done_after: int):
        self.done_after, self.calls = done_after, 0

    def __call__(self, obs, info):
        self.calls += 1
        return np.zeros(7, np.float32)

    @property
    def done(self) -> bool:
        return self.calls >= self.done_after


def counting_policy(task: int, seed: int) -> CountingPolicy:
    """A policy factory: episodes of different lengths per job seed."""
    return CountingPolicy(3 + seed % 4)


class NoisyJump(Jump):
    """``Jump`` with points drawn from ``np_random`` (so each episode depends on its seed) and the
    task named by its index; slippage (any anomaly) is the jump itself, at frame 4."""

    def __init__(self, task: int):
        super().__init__(jump_at=4, length=10**6, task=TASKS[task % 2], success_at=3)
        self.observation_space = gym.spaces.Dict(
            {
                "points": gym.spaces.Box(-2, 2, (4, 2), np.float32),
                "robot_state": gym.spaces.Box(-np.inf, np.inf, (16,), np.float32),
            }
        )

    def _obs(self):
        obs = super()._obs()
        obs["points"] = obs["points"] + self.np_random.normal(0, 0.05, (4, 2)).astype(np.float32)
        return obs


def noisy_jump_env(task: int, max_steps: int, env_kwargs: dict) -> gym.Env:
    """An ``env_factory`` for ``run_live``: :class:`NoisyJump` behind a ``TimeLimit`` and an
    ``AnomalyInjectionWrapper``."""
    env = gym.wrappers.TimeLimit(NoisyJump(task), max_episode_steps=max_steps)
    return AnomalyInjectionWrapper(env, None)

"""For the monitoring contract tests (``tests/monitoring``): tiny detectors of every kind trained
on toy tasks, recorded toy episodes and an env that replays them (no LIBERO scene: seconds)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

WINDOW, NUM_POINTS, LENGTH = 6, 8, 40
TASKS = {"task_right": 0.0, "task_up": np.pi / 2}
PROMPTS = {"task_right": "move the objects right", "task_up": "move the objects up"}
KINDS = (
    "rcnf",
    "faildetect",
    "mahalanobis",
    "knn",
    "context",
    "per_task",
    "state_referenced",
    "onnx_rcnf",  # exported (rcnf-gym export) and scored by ONNX Runtime
    "onnx_faildetect",
)


def toy_episode(
    task: str, rng: np.random.Generator, length: int = LENGTH, jump_at: int | None = None
) -> dict:
    """Points drifting along the task's direction, a robot state that follows their centre;
    from ``jump_at`` on the points sit 0.3 away from where they should (an anomaly)."""
    angle = TASKS[task]
    direction = np.array([np.cos(angle), np.sin(angle)])
    t = np.arange(length)[:, None, None]
    base = np.linspace(-0.2, 0.2, NUM_POINTS * 2).reshape(NUM_POINTS, 2)
    points = (
        base
        + rng.uniform(-0.1, 0.1, 2)
        + 0.015 * t * direction
        + rng.normal(0, 0.01, (length, NUM_POINTS, 2))
    )
    if jump_at is not None:
        points[jump_at:] += 0.3
    state = rng.normal(0, 0.01, (length, 16))
    state[:, 9:11] += points.mean(axis=1)
    state[:, 11] = 0.01 * np.arange(length)
    return {"points": points.astype(np.float32), "robot_state": state.astype(np.float32), "task": task}


def toy_windows(n_episodes: int, seed: int, first_episode: int = 0):
    from rcnf_gym.data.windows import ArrayWindowDataset

    rng = np.random.default_rng(seed)
    episodes = []
    for _ in range(n_episodes):
        for task in TASKS:
            episodes.append({**toy_episode(task, rng), "episode": first_episode + len(episodes)})
    return ArrayWindowDataset.from_episodes(episodes, window=WINDOW, pad_start=True, prompts=PROMPTS)


def only(dataset, task):
    from rcnf_gym.data.windows import ArrayWindowDataset

    keep = np.array([k == task for k in dataset.task])
    return ArrayWindowDataset(
        dataset.points[keep],
        dataset.robot_state[keep],
        [task] * int(keep.sum()),
        episode=dataset.episode[keep],
        t=dataset.t[keep],
        prompts=PROMPTS,
    )


def build(kind: str, train, s1, s2):
    """A detector of ``kind``, trained on ``train`` and calibrated on ``s1``/``s2``."""
    from rcnf_gym.detectors.baselines import KNNDetector, MahalanobisDetector
    from rcnf_gym.detectors.faildetect.detector import FailDetectDetector
    from rcnf_gym.detectors.per_task import PerTaskDetector
    from rcnf_gym.detectors.rcnf.detector import RCNFDetector
    from rcnf_gym.detectors.state_reference import StateReferencedDetector

    if kind.startswith("onnx_"):  # the detector of that kind, exported and read back
        from rcnf_gym.detectors.base import from_bytes
        from rcnf_gym.detectors.export import export_bytes

        return from_bytes(export_bytes(build(kind.removeprefix("onnx_"), train, s1, s2)))
    if kind == "rcnf":
        det = RCNFDetector(window=WINDOW, num_points=NUM_POINTS, flow_steps=2, hidden=16, heads=2)
        det.fit(train, epochs=2, batch_size=64, progress=False)
    elif kind == "faildetect":
        det = FailDetectDetector(
            window=WINDOW, num_points=NUM_POINTS, down_dims=(8, 16), step_embed_dim=8, task_dim=4
        )
        det.fit(train, epochs=2, batch_size=64, progress=False)
    elif kind == "mahalanobis":
        det = MahalanobisDetector().fit(train)
    elif kind == "knn":
        det = KNNDetector(k=3).fit(train)
    elif kind == "context":
        from rcnf_gym.detectors.context import ContextKNNDetector

        det = ContextKNNDetector(window=WINDOW, short_window=3, k=3).fit(train)
    elif kind == "per_task":
        right = KNNDetector(k=3).fit(only(train, "task_right"))
        right.calibrate(only(s1, "task_right"), only(s2, "task_right"))
        up = MahalanobisDetector().fit(only(train, "task_up"))
        up.calibrate(only(s1, "task_up"), only(s2, "task_up"))
        return PerTaskDetector({"right": right, "up": up})
    elif kind == "state_referenced":
        det = StateReferencedDetector(MahalanobisDetector().fit(train), k=3)
    else:
        raise AssertionError(kind)
    det.calibrate(s1, s2)
    return det


class Replay(gym.Env):
    """Replays recorded episodes frame by frame (the ``init_state_id`` reset option picks one):
    LIBERO-shaped observations and infos; truncated at the episode's last frame."""

    observation_space = gym.spaces.Dict(
        {
            "points": gym.spaces.Box(-np.inf, np.inf, (NUM_POINTS, 2), np.float32),
            "robot_state": gym.spaces.Box(-np.inf, np.inf, (16,), np.float32),
        }
    )
    action_space = gym.spaces.Box(-1, 1, (7,), np.float32)

    def __init__(self, episodes: list[dict], which: int = 0) -> None:
        self.episodes, self.which, self.t = episodes, which, 0

    def _obs(self):
        ep = self.episodes[self.which]
        return {"points": ep["points"][self.t].copy(), "robot_state": ep["robot_state"][self.t].copy()}

    def _info(self):
        return {"task_name": self.episodes[self.which]["task"], "is_success": True}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.which = int((options or {}).get("init_state_id", self.which))
        self.t = 0
        return self._obs(), self._info()

    def step(self, action):
        self.t += 1
        last = self.t >= len(self.episodes[self.which]["points"]) - 1
        return self._obs(), 0.0, False, last, self._info()

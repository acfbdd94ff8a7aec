"""``RCNFMonitorWrapper(score_every=k)``: scores every k-th step, repeats the last verdict between."""

import gymnasium as gym
import numpy as np
import pytest
from monitor_standins import libero_like_observation_space

from rcnf_gym.wrappers import RCNFMonitorWrapper, VectorRCNFMonitor


class Line(gym.Env):
    """A point moving +1 along x every step; its x is the 'anomaly score' of a window."""

    observation_space = libero_like_observation_space(2)
    action_space = gym.spaces.Box(-1, 1, (7,), np.float32)

    def _obs(self):
        state = np.zeros(16, np.float32)
        state[9] = self.x
        return {"points": np.zeros((2, 2), np.float32), "robot_state": state}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = 0.0
        return self._obs(), {"task_name": "T"}

    def step(self, action):
        self.x += 1.0
        return self._obs(), 0.0, False, False, {"task_name": "T"}


class LastX:
    window = 2

    def __init__(self):
        self.calls = 0
        self.sizes = []

    def score(self, batch):
        self.calls += 1
        self.sizes.append(len(batch["task"]))
        return np.asarray(batch["robot_state"])[:, -1, 9].astype(np.float64)

    def threshold(self, task):
        return 4.5


def test_score_every_k_scores_at_reset_and_every_kth_step_and_repeats_the_last_verdict():
    detector = LastX()
    env = RCNFMonitorWrapper(Line(), detector, score_every=3)
    _, info = env.reset(seed=0)
    seen = [(info["anomaly_score"], info["anomaly_detected"])]
    for _ in range(9):
        _, _, _, _, info = env.step(np.zeros(7, np.float32))
        seen.append((info["anomaly_score"], info["anomaly_detected"]))
    assert [s for s, _ in seen] == [0, 0, 0, 3, 3, 3, 6, 6, 6, 9]
    assert [d for _, d in seen] == [False] * 6 + [True] * 4  # 6 > 4.5 first seen at step 6
    assert detector.calls == 4 and isinstance(info["anomaly_score"], float)
    assert env.scores == [s for s, _ in seen]
    env.reset(seed=1)  # the count starts again at reset
    assert detector.calls == 5


def test_score_every_one_is_every_step_and_bad_values_raise():
    detector = LastX()
    env = RCNFMonitorWrapper(Line(), detector)
    env.reset(seed=0)
    for _ in range(4):
        env.step(np.zeros(7, np.float32))
    assert detector.calls == 5
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="score_every: got"):
            RCNFMonitorWrapper(Line(), detector, score_every=bad)


def test_vector_monitor_score_every_matches_the_per_env_monitor_and_batches_the_sub_envs_due():
    """Sub-envs out of step (episodes of 4 and 6 steps): each is scored at its own frames 0, 3, 6, ..."""
    makers = [lambda n=n: gym.wrappers.TimeLimit(Line(), n) for n in (4, 6)]
    detector = LastX()
    vec = VectorRCNFMonitor(gym.vector.SyncVectorEnv(makers), detector, score_every=3)
    per_env = gym.vector.SyncVectorEnv(
        [lambda m=m: RCNFMonitorWrapper(m(), LastX(), score_every=3) for m in makers]
    )
    infos_vec, infos_ref = vec.reset(seed=0)[1], per_env.reset(seed=0)[1]
    for step in range(14):  # crosses several autoresets of both
        for key in ("anomaly_score", "anomaly_threshold", "anomaly_detected"):
            np.testing.assert_array_equal(infos_vec[key], infos_ref[key], err_msg=f"{key} at step {step}")
        assert infos_vec["anomaly_score"].dtype == np.float64 and infos_vec["anomaly_detected"].dtype == bool
        actions = np.zeros((2, 7), np.float32)
        infos_vec, infos_ref = vec.step(actions)[4], per_env.step(actions)[4]
    assert detector.calls < 15 and sum(detector.sizes) < 2 * 15  # not every sub-env every step
    assert max(detector.sizes) == 2  # the sub-envs due together go in one call
    with pytest.raises(ValueError, match="score_every: got 0"):
        VectorRCNFMonitor(gym.vector.SyncVectorEnv(makers), detector, score_every=0)

"""Monitor bookkeeping on a stand-in env and detector (a mock is fine here), plus one real-env run."""

import gymnasium as gym
import numpy as np
import pytest
from monitor_standins import Jump, StepDetector

from rcnf_gym.errors import BadValueError
from rcnf_gym.wrappers import RCNFMonitorWrapper, VectorRCNFMonitor

MONITOR_KEYS = {"anomaly_score": float, "anomaly_threshold": float, "anomaly_detected": bool}


def test_info_keys_and_types_are_identical_on_reset_and_step():
    env = RCNFMonitorWrapper(Jump(), StepDetector())
    _, info = env.reset(seed=0)
    infos = [info] + [env.step(np.zeros(7))[4] for _ in range(5)]
    for info in infos:
        for key, kind in MONITOR_KEYS.items():
            assert type(info[key]) is kind, key


def test_score_equals_the_detectors_score_of_the_same_window():
    detector = StepDetector()
    env = RCNFMonitorWrapper(Jump(jump_at=3), detector)
    obs, info = env.reset(seed=0)
    frames = [obs]
    for _ in range(6):
        obs, *_, info = env.step(np.zeros(7))
        frames.append(obs)
    window = {
        "points": np.stack([f["points"] for f in frames[-4:]])[None],
        "robot_state": np.stack([f["robot_state"] for f in frames[-4:]])[None],
        "task": ["TASK_A"],
    }
    assert info["anomaly_score"] == float(StepDetector().score(window)[0])
    np.testing.assert_array_equal(detector.calls[-1]["robot_state"][0, :, 0], [3, 4, 5, 6])


def test_padded_window_before_it_is_full_and_detection_at_the_right_step():
    env = RCNFMonitorWrapper(Jump(jump_at=6), StepDetector())
    obs, info = env.reset(seed=0)
    detector_calls = env.detector.calls
    np.testing.assert_array_equal(detector_calls[0]["robot_state"][0, :, 0], [0, 0, 0, 0])  # frame 0 repeated
    detected = [info["anomaly_detected"]] + [env.step(np.zeros(7))[4]["anomaly_detected"] for _ in range(9)]
    # the jump between frames 5 and 6 is inside the windows ending at frames 6, 7 and 8
    assert detected == [False] * 6 + [True] * 3 + [False]


def test_user_thresholds_override_the_calibrated_ones():
    assert RCNFMonitorWrapper(Jump(), StepDetector(), threshold=0.5).reset()[1]["anomaly_threshold"] == 0.5
    assert RCNFMonitorWrapper(Jump(task="TASK_B"), StepDetector()).reset()[1]["anomaly_threshold"] == 2.0
    with pytest.raises(
        BadValueError, match=r"threshold: got \{'TASK_B': 1.0\}, expected a threshold for task 'TASK_A'"
    ):
        RCNFMonitorWrapper(Jump(), StepDetector(), threshold={"TASK_B": 1.0}).reset()


def test_nan_observation_is_a_clear_error():
    class Broken(Jump):
        def _obs(self):
            obs = super()._obs()
            obs["points"][0, 0] = np.nan
            return obs

    with pytest.raises(ValueError, match="NaN or inf"):
        RCNFMonitorWrapper(Broken(), StepDetector()).reset()


@pytest.mark.parametrize("vector_cls", [gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv])
def test_per_env_monitor_in_vector_envs_with_next_step_autoreset(vector_cls):
    kwargs = {"context": "spawn"} if vector_cls is gym.vector.AsyncVectorEnv else {}
    envs = vector_cls([lambda: RCNFMonitorWrapper(Jump(jump_at=20, length=5), StepDetector())] * 2, **kwargs)
    try:
        obs, infos = envs.reset(seed=0)
        assert infos["anomaly_score"].dtype == np.float64 and infos["anomaly_detected"].dtype == bool
        for _ in range(12):  # crosses two autoresets
            obs, _, _, truncated, infos = envs.step(envs.action_space.sample())
            assert not infos["anomaly_detected"].any()  # windows restart with each episode: no spurious jump
            assert infos["anomaly_score"].dtype == np.float64
    finally:
        envs.close()


def test_vector_monitor_scores_all_sub_envs_in_one_call_and_restarts_windows():
    detector = StepDetector()
    envs = VectorRCNFMonitor(gym.vector.SyncVectorEnv([lambda: Jump(jump_at=3, length=5)] * 3), detector)
    obs, infos = envs.reset(seed=0)
    assert len(detector.calls) == 1 and detector.calls[0]["points"].shape == (3, 4, 4, 2)
    scores, detected = [infos["anomaly_score"][0]], [bool(infos["anomaly_detected"][0])]
    for _ in range(11):
        obs, _, terminated, truncated, infos = envs.step(envs.action_space.sample())
        scores.append(infos["anomaly_score"][0])
        detected.append(bool(infos["anomaly_detected"][0]))
    assert len(detector.calls) == 12  # one batched call per step, not one per sub-env
    # frames 0-5, then the autoreset frame 0 and 1-5 again: the jump (frames 2-3) is seen at 3, 4, 5
    assert detected == [False, False, False, True, True, True] * 2
    # the same scores as the per-env monitor over the same two episodes
    per_env = RCNFMonitorWrapper(Jump(jump_at=3, length=5), StepDetector())
    reference = []
    for _ in range(2):
        reference.append(per_env.reset(seed=0)[1]["anomaly_score"])
        reference += [per_env.step(np.zeros(7))[4]["anomaly_score"] for _ in range(5)]
    assert scores == reference


class BandDetector(StepDetector):
    """A StepDetector with a time-varying threshold, like FailDetect's functional band."""

    def threshold_at(self, task, t):
        return 100.0 + np.asarray(t, dtype=np.float64) if np.ndim(t) else 100.0 + float(t)


def test_a_time_varying_threshold_follows_the_frame_index():
    env = RCNFMonitorWrapper(gym.wrappers.TimeLimit(Jump(jump_at=50, length=10**6), 5), BandDetector())
    _, info = env.reset(seed=0)
    seen = [info["anomaly_threshold"]]
    for _ in range(4):
        *_, info = env.step(np.zeros(7, np.float32))
        seen.append(info["anomaly_threshold"])
    assert seen == [100.0, 101.0, 102.0, 103.0, 104.0]
    vec = VectorRCNFMonitor(
        gym.vector.SyncVectorEnv([lambda: gym.wrappers.TimeLimit(Jump(), 3)] * 2), BandDetector()
    )
    _, infos = vec.reset(seed=0)
    levels = [infos["anomaly_threshold"].tolist()]
    for _ in range(4):  # the sub-envs end after 3 steps; the autoreset step restarts the clock
        *_, infos = vec.step(np.zeros((2, 7), np.float32))
        levels.append(infos["anomaly_threshold"].tolist())
    assert levels == [[100.0] * 2, [101.0] * 2, [102.0] * 2, [103.0] * 2, [100.0] * 2]
    fixed = RCNFMonitorWrapper(Jump(), BandDetector(), threshold=0.5)  # a user value stays fixed
    assert fixed.reset(seed=0)[1]["anomaly_threshold"] == 0.5

"""``RCNFMonitorWrapper(asynchronous=True)``: scoring in a process of its own, one step behind."""

import gymnasium as gym
import numpy as np
import pytest
from monitor_standins import FailingDetector, Jump, StepDetector

from rcnf_gym.wrappers import RCNFMonitorWrapper
from rcnf_gym.wrappers.scoring_process import ScoringProcess

KEYS = ("anomaly_score", "anomaly_threshold", "anomaly_detected")


def infos_of(env, steps, seed=0):
    _, info = env.reset(seed=seed)
    infos = [info]
    for _ in range(steps):
        *_, terminated, truncated, info = env.step(np.zeros(7, np.float32))
        infos.append(info)
        if terminated or truncated:
            break
    return infos


def test_async_reports_the_previous_frames_verdict_and_waits_at_reset_and_at_the_end():
    make = lambda: gym.wrappers.TimeLimit(Jump(jump_at=5, length=10**6), 9)  # noqa: E731
    sync = infos_of(RCNFMonitorWrapper(make(), StepDetector()), 20)
    env = RCNFMonitorWrapper(make(), StepDetector(), asynchronous=True)
    try:
        infos = infos_of(env, 20)
        assert len(infos) == len(sync) == 10
        for key in KEYS:
            got = [i[key] for i in infos]
            want = [s[key] for s in sync]
            assert got[0] == want[0] and got[-1] == want[-1]  # frame 0 and the final frame: waited for
            assert got[1:-1] == want[:-2]  # every other step: the window of one frame earlier
            assert all(type(g) is type(w) for g, w in zip(got, want, strict=True))
        assert [i["anomaly_detected"] for i in infos] == [False] * 6 + [True] * 3 + [False]
        again = infos_of(env, 20, seed=1)  # a second episode restarts cleanly
        assert [i["anomaly_score"] for i in again] == [i["anomaly_score"] for i in infos]
    finally:
        env.close()
    assert env.scoring is None  # close() stopped the process


def test_async_with_score_every_and_a_real_rcnf_detector(tiny_rcnf):
    detector, num_points = tiny_rcnf

    class Moving(gym.Env):
        observation_space = gym.spaces.Dict(
            {
                "points": gym.spaces.Box(-1, 1, (num_points, 2), np.float32),
                "robot_state": gym.spaces.Box(-np.inf, np.inf, (16,), np.float32),
            }
        )
        action_space = gym.spaces.Box(-1, 1, (7,), np.float32)

        def _obs(self):
            pts = np.linspace(-0.5, 0.5, 2 * num_points, dtype=np.float32).reshape(num_points, 2)
            return {"points": pts + 0.02 * self.t, "robot_state": np.full(16, 0.1 * self.t, np.float32)}

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.t = 0
            return self._obs(), {"task_name": "task_right"}

        def step(self, action):
            self.t += 1
            return self._obs(), 0.0, False, self.t >= 7, {"task_name": "task_right"}

    sync = infos_of(RCNFMonitorWrapper(Moving(), detector, threshold=0.0, score_every=2), 10)
    env = RCNFMonitorWrapper(Moving(), detector, threshold=0.0, score_every=2, asynchronous=True)
    try:
        scores = [i["anomaly_score"] for i in infos_of(env, 10)]
    finally:
        env.close()
    want = [i["anomaly_score"] for i in sync]  # frames 0, 0, 2, 2, 4, 4, 6, 7
    np.testing.assert_allclose(scores[0], want[0], rtol=1e-6)  # the detector's bytes: the same flow
    np.testing.assert_allclose(scores[1:-1], [want[0], *want[1:-2]], rtol=1e-6)
    np.testing.assert_allclose(scores[-1], want[-1], rtol=1e-6)


@pytest.fixture(scope="module")
def tiny_rcnf():
    from rcnf_gym.data.windows import ArrayWindowDataset
    from rcnf_gym.detectors.rcnf.detector import RCNFDetector

    rng = np.random.default_rng(0)
    ds = ArrayWindowDataset(rng.uniform(-1, 1, (8, 4, 3, 2)), rng.normal(size=(8, 4, 16)), ["task_right"] * 8)
    return RCNFDetector(window=4, num_points=3, flow_steps=1, hidden=8).fit(ds, epochs=1, progress=False), 3


def test_scoring_process_errors_are_reported_and_misuse_is_refused():
    with ScoringProcess(FailingDetector()) as scorer:
        with pytest.raises(RuntimeError, match="nothing submitted"):
            scorer.result()
        scorer.submit({"points": np.zeros((1, 2, 2, 2))})
        with pytest.raises(RuntimeError, match="already being scored"):
            scorer.submit({})
        with pytest.raises(RuntimeError, match="the scoring process failed: ValueError: bad window"):
            scorer.result()
    with pytest.raises(TypeError, match="has no score"):
        ScoringProcess(object())

    class Local(StepDetector):  # a class defined in a function cannot be pickled
        pass

    with pytest.raises(TypeError, match="cannot be sent to the scoring process"):
        ScoringProcess(Local())


def test_inside_an_async_vector_env_worker_it_is_a_clear_error():
    from monitor_standins import async_monitored_jump

    envs = gym.vector.AsyncVectorEnv([async_monitored_jump], context="spawn")
    try:
        with pytest.raises(RuntimeError, match="daemonic process"):
            envs.reset(seed=0)
    finally:
        envs.close(terminate=True)

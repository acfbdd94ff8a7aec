"""The monitoring contract: the same episode gives the same scores, thresholds and verdicts in
every monitor and evaluation path, for every detector kind.

Paths: ``RCNFMonitorWrapper`` (batch 1), ``VectorRCNFMonitor`` (both episodes in one batch),
``SB3RCNFMonitor`` (SB3's auto-reset), the live evaluator's runner (``run_live``), the offline
scorer (``score_benchmark`` on a benchmark file) and the window datasets detectors calibrate on
(``ArrayWindowDataset.from_episodes`` / ``HDF5WindowDataset`` with ``pad_start``). Scores agree
to :func:`~rcnf_gym.monitoring.score_rtol` (float32 rounding of RC-NF's and FailDetect's networks
at different batch sizes), thresholds and verdicts exactly.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from monitoring_contract import KINDS, LENGTH, WINDOW

from rcnf_gym.monitoring import detector_warmup, frame_verdicts, score_rtol, threshold_at

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")

KEYS = ("anomaly_score", "anomaly_threshold", "anomaly_detected")


def as_record(infos) -> dict[str, np.ndarray]:
    """Per-frame arrays of the three monitor keys out of a list of infos."""
    return {k: np.array([info[k] for info in infos]) for k in KEYS}


def gym_monitor(detector, episodes, replay):
    from rcnf_gym.wrappers import RCNFMonitorWrapper

    out = []
    for which in range(len(episodes)):
        env = RCNFMonitorWrapper(replay(episodes, which), detector)
        _, info = env.reset(seed=0)
        infos, done = [info], False
        while not done:
            *_, terminated, truncated, info = env.step(np.zeros(7, np.float32))
            infos.append(info)
            done = terminated or truncated
        out.append(as_record(infos))
    return out


def vector_monitor(detector, episodes, replay):
    from rcnf_gym.wrappers import VectorRCNFMonitor

    envs = VectorRCNFMonitor(
        gym.vector.SyncVectorEnv([lambda w=w: replay(episodes, w) for w in range(len(episodes))]), detector
    )
    _, infos = envs.reset(seed=0)
    steps = [infos]
    for _ in range(LENGTH - 1):  # both episodes end together at their last frame
        *_, infos = envs.step(np.zeros((len(episodes), 7), np.float32))
        steps.append(infos)
    return [{k: np.array([s[k][i] for s in steps]) for k in KEYS} for i in range(len(episodes))]


def sb3_monitor(detector, episodes, replay):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from rcnf_gym.wrappers import SB3RCNFMonitor

    venv = SB3RCNFMonitor(
        DummyVecEnv([lambda w=w: replay(episodes, w) for w in range(len(episodes))]), detector
    )
    venv.reset()
    first = [dict(info) for info in venv.reset_infos]
    steps = []
    for _ in range(LENGTH - 1):  # the last step ends both: its infos score the terminal frame
        _, _, dones, infos = venv.step(np.zeros((len(episodes), 7), np.float32))
        steps.append(infos)
    assert dones.all()
    return [as_record([first[i]] + [s[i] for s in steps]) for i in range(len(episodes))]


class Finishing:
    """A policy that is ``done`` early enough for the live runner to end its episode at the
    recorded episode's last step (``IDLE_STEPS`` idle steps after ``done``)."""

    def __init__(self, done_after: int) -> None:
        self.done_after, self.calls = done_after, 0

    def __call__(self, obs, info):
        self.calls += 1
        return np.zeros(7, np.float32)

    @property
    def done(self) -> bool:
        return self.calls >= self.done_after


def live(detector, episodes, replay):
    """The live evaluator's runner: both episodes as two jobs in two sub-envs of one vector env."""
    from rcnf_gym.data.collect import IDLE_STEPS, EpisodeJob
    from rcnf_gym.eval.live import run_live
    from rcnf_gym.wrappers import AnomalyInjectionWrapper

    def factory(task, max_steps, env_kwargs):
        return AnomalyInjectionWrapper(replay(episodes), None)

    jobs = [EpisodeJob(0, which, 1) for which in range(len(episodes))]
    scored, records = run_live(
        {"d": detector},
        jobs,
        num_envs=2,
        policy_factory=lambda task, seed: Finishing(LENGTH - IDLE_STEPS),
        max_steps=LENGTH,
        env_factory=factory,
        vectorization="sync",
        progress=False,
    )
    assert all(r.kept for r in records), [r.reason for r in records]
    return scored["d"]


def offline(detector, episodes, tmp_path):
    """The offline scorer on a benchmark file holding the episodes."""
    from fake_episodes import fake_episode

    from rcnf_gym.data.episodes import write_episode_file
    from rcnf_gym.eval.offline import score_benchmark

    stored = []
    for which, ep in enumerate(episodes):
        rec = fake_episode(LENGTH, task=ep["task"], init_state_id=which, split="test")
        rec.update(points=ep["points"], robot_state=ep["robot_state"])
        stored.append((f"ep{which}", rec))
    path = tmp_path / "bench.h5"
    write_episode_file(path, stored, {"num_points": ep["points"].shape[1], "point_source": "geometry"})
    return path, list(score_benchmark(detector, path))


@pytest.mark.parametrize("kind", KINDS)
def test_every_monitor_and_evaluation_gives_the_same_scores_thresholds_and_verdicts(
    kind, detectors, episodes, replay, tmp_path
):
    from rcnf_gym.data.demos import HDF5WindowDataset
    from rcnf_gym.data.windows import ArrayWindowDataset

    detector = detectors[kind]
    rtol = score_rtol(detector)
    reference = gym_monitor(detector, episodes, replay)
    path, scored_offline = offline(detector, episodes, tmp_path)
    online = {
        "VectorRCNFMonitor": vector_monitor(detector, episodes, replay),
        "SB3RCNFMonitor": sb3_monitor(detector, episodes, replay),
    }
    scored_live = live(detector, episodes, replay)
    datasets = {
        "ArrayWindowDataset": ArrayWindowDataset.from_episodes(episodes, window=WINDOW, pad_start=True),
        "HDF5WindowDataset": HDF5WindowDataset(path, window=WINDOW, pad_start=True),
    }
    from_datasets = {
        name: detector.score_dataset(ds)[0].reshape(len(episodes), LENGTH) for name, ds in datasets.items()
    }

    for which, ref in enumerate(reference):
        task = episodes[which]["task"]
        assert len(ref["anomaly_score"]) == LENGTH
        # what the monitor reports is the monitoring core's threshold and verdict
        np.testing.assert_array_equal(
            ref["anomaly_threshold"], [threshold_at(detector, task, t) for t in range(LENGTH)]
        )
        warmup = detector_warmup(detector)
        np.testing.assert_array_equal(
            ref["anomaly_detected"],
            frame_verdicts(ref["anomaly_score"], ref["anomaly_threshold"], WINDOW, warmup),
        )
        assert not ref["anomaly_detected"][:warmup].any()
        assert warmup == (WINDOW - 1 if kind != "context" else detector.short_window - 1)

        for name, records in online.items():
            got = records[which]
            np.testing.assert_allclose(got["anomaly_score"], ref["anomaly_score"], rtol=rtol, err_msg=name)
            np.testing.assert_array_equal(got["anomaly_threshold"], ref["anomaly_threshold"], err_msg=name)
            np.testing.assert_array_equal(got["anomaly_detected"], ref["anomaly_detected"], err_msg=name)

        # the evaluations: per-frame scores and thresholds, the verdict is their alarms
        off = scored_offline[which]
        lv = scored_live[which]
        assert (off.task, lv.task) == (task, task)
        for name, e, frames in (("offline", off, LENGTH), ("live", lv, LENGTH - 1)):
            assert len(e.scores) == frames, name  # live scores the frames before each action
            np.testing.assert_allclose(e.scores, ref["anomaly_score"][:frames], rtol=rtol, err_msg=name)
            thresholds = np.broadcast_to(e.threshold, (frames,))
            np.testing.assert_array_equal(thresholds, ref["anomaly_threshold"][:frames], err_msg=name)
            np.testing.assert_array_equal(
                e.alarms(WINDOW - 1), ref["anomaly_detected"][:frames], err_msg=name
            )
        for name, scores in from_datasets.items():
            np.testing.assert_allclose(scores[which], ref["anomaly_score"], rtol=rtol, err_msg=name)

    # the test means something: the anomalous episode alarms, and no score sits so close to its
    # threshold that the tolerance could flip a verdict (twice the tolerance: the paths' measured
    # differences are a hundredth of it)
    assert reference[0]["anomaly_detected"].any() or kind == "faildetect"
    for ref in reference:
        margin = np.abs(ref["anomaly_score"] - ref["anomaly_threshold"])
        assert (margin > 2 * rtol * np.abs(ref["anomaly_threshold"])).all()


def test_sb3_monitor_takes_faildetects_band_level_at_each_frame(detectors, episodes, replay):
    """SB3RCNFMonitor used the band's static maximum where the gymnasium monitors use its level at
    the frame; now all three report the level (the static maximum is far above it here)."""
    detector = detectors["faildetect"]
    (got, _) = sb3_monitor(detector, episodes, replay)
    task = episodes[0]["task"]
    levels = np.array([detector.threshold_at(task, t) for t in range(LENGTH)])
    np.testing.assert_array_equal(got["anomaly_threshold"], levels)
    assert (levels < detector.threshold(task)).any()

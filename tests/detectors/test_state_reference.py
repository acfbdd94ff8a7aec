"""StateReferencedDetector: the referenced score, leave-one-episode-out calibration, checkpoints,
the ``reference`` command and bad input."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import pytest

from rcnf_gym.cli import main
from rcnf_gym.data.windows import ArrayWindowDataset, check_batch
from rcnf_gym.detectors import load
from rcnf_gym.detectors.base import Detector
from rcnf_gym.detectors.baselines import KNNDetector, MahalanobisDetector
from rcnf_gym.detectors.state_reference import StateReferencedDetector, state_features


class PhaseScore(Detector):
    """A stand-in base detector whose score is the robot state's first number plus the points' mean
    x: a "phase" (state 0 or 10) sets a normal score level, the points add the anomaly."""

    kind = "phase_score_test"
    window = 4

    def fit(self, train, val=None, **kw):
        return self

    def score(self, batch: Mapping[str, Any]) -> np.ndarray:
        check_batch(batch)
        return np.asarray(batch["robot_state"])[:, -1, 0] + np.asarray(batch["points"])[:, -1, :, 0].mean(1)

    def checkpoint(self):
        return {"config": {}, "state_dict": {}}

    @classmethod
    def from_checkpoint(cls, ckpt):
        return cls()


def phase_windows(phases, bumps, episodes, rng, task="a"):
    """Windows whose robot state sits at ``phase`` (plus a little noise) and whose points sit at x = ``bump``."""
    n = len(phases)
    state = np.zeros((n, 4, 16))  # only the first number varies (the others never do: left unscaled)
    state[:, :, 0] = np.asarray(phases, float)[:, None] + rng.normal(0, 0.01, (n, 1))  # steady in a window
    points = np.zeros((n, 4, 3, 2))
    points[..., 0] = np.asarray(bumps, float)[:, None, None]
    return ArrayWindowDataset(points, state, [task] * n, episode=np.asarray(episodes))


def test_state_features_are_the_last_state_and_its_change():
    rs = np.arange(2 * 3 * 16, dtype=float).reshape(2, 3, 16)
    f = state_features(rs)
    assert f.shape == (2, 32)
    np.testing.assert_array_equal(f[:, :16], rs[:, -1])
    np.testing.assert_array_equal(f[:, 16:], rs[:, -1] - rs[:, 0])
    with pytest.raises(ValueError, match=r"robot_state must have shape \(B, T, D\); got \(3, 16\)"):
        state_features(rs[0])


def test_a_phases_own_level_is_taken_out():
    rng = np.random.default_rng(0)
    # calibration: 6 episodes, each with 10 windows in phase 0 and 10 in phase 10, no bump
    phases = np.tile(np.r_[np.zeros(10), np.full(10, 10.0)], 6)
    calib = phase_windows(phases, np.zeros(120), np.repeat(np.arange(6), 20), rng)
    det = StateReferencedDetector(PhaseScore(), k=3, reach=None)  # the local level only
    det.calibrate(calib, calib, alpha=0.2)
    # a normal phase-10 window against an anomalous (bump 3) phase-0 window
    test = phase_windows([10.0, 0.0], [0.0, 3.0], [0, 1], rng)
    batch = test.get_batch([0, 1])
    raw = PhaseScore().score(batch)
    assert raw[0] > raw[1]  # the raw score ranks the normal phase above the anomaly
    referenced = det.score(batch)
    assert referenced[1] > referenced[0]  # referenced, the anomaly comes first
    np.testing.assert_allclose(referenced, [0.0, 3.0], atol=0.05)
    assert det.thresholds["a"] < 1.0 < 3.0  # and the calibrated threshold lies between them


def test_an_unseen_robot_state_falls_back_to_the_tasks_median_score():
    rng = np.random.default_rng(2)
    # phase 0 scores 0, phase 10 scores 10, phase 2 (a fifth of the windows) scores 1: median 1
    phases = np.tile(np.r_[np.zeros(4), np.full(4, 10.0), np.full(2, 2.0)], 6)
    calib = phase_windows(phases, np.where(phases == 2.0, -1.0, 0.0), np.repeat(np.arange(6), 10), rng)
    det = StateReferencedDetector(PhaseScore(), k=3, reach=0.9)
    det.calibrate(calib, calib, alpha=0.2)
    reference = det.reference["a"]
    assert reference.typical == pytest.approx(1.0, abs=0.05) and reference.reach > 0
    test = phase_windows([10.0, 40.0], [0.0, 0.0], [0, 1], rng).get_batch([0, 1])
    local = StateReferencedDetector(PhaseScore(), k=3, reach=None)
    local.calibrate(calib, calib, alpha=0.2)
    # phase 10 is familiar: its own level (10) comes off; phase 40 was never seen: the median (1) does
    np.testing.assert_allclose(det.score(test), [0.0, 39.0], atol=0.1)
    np.testing.assert_allclose(local.score(test), [0.0, 30.0], atol=0.1)  # the nearest phase's level
    with pytest.raises(ValueError, match="reach must be a quantile in \\(0, 1\\), or None; got 1.5"):
        StateReferencedDetector(PhaseScore(), reach=1.5)


def test_calibration_windows_are_judged_against_the_other_episodes():
    rng = np.random.default_rng(1)
    # two episodes in the same state, scores 0 (calib1) and 2 (calib2): pooled, each is judged
    # against the other, deviating by -2 and +2 (against itself each would deviate by 0)
    s1 = phase_windows(np.zeros(10), np.zeros(10), np.zeros(10), rng)
    s2 = phase_windows(np.zeros(10), np.full(10, 2.0), np.zeros(10), rng)
    det = StateReferencedDetector(PhaseScore(), k=1)
    assert det.calibrate(s1, s2, alpha=0.5)["a"] == pytest.approx(2.0, abs=0.05)
    assert det.calibration["reference"] == "state" and det.calibration["k"] == 1
    # the paper's split: calib1 (score 0) is the reference, calib2 (score 2) gives the deviations
    assert det.calibrate(s1, s2, alpha=0.5, pooled=False)["a"] == pytest.approx(2.0, abs=0.05)
    assert det.score(s2.get_batch([0]))[0] == pytest.approx(2.0, abs=0.05)


def test_checkpoint_round_trip_and_the_reference_command(make_toy_episodes, tmp_path, monkeypatch):
    from rcnf_gym.detectors import training

    angles = {"task_right": 0.0, "task_up": np.pi / 2}
    train = ArrayWindowDataset.from_episodes(make_toy_episodes(angles, 3, 16, 8, 0), window=6)
    calib1, calib2 = (
        ArrayWindowDataset.from_episodes(make_toy_episodes(angles, 3, 16, 8, seed), window=6)
        for seed in (1, 3)
    )
    test = ArrayWindowDataset.from_episodes(make_toy_episodes(angles, 1, 16, 8, 2), window=6)
    base = MahalanobisDetector().fit(train)
    base.save(tmp_path / "base" / "model.pt")
    det = StateReferencedDetector(base, k=4)
    det.calibrate(calib1, calib2, alpha=0.25)
    batch = test.get_batch(np.arange(len(test)))
    path = det.save(tmp_path / "ref" / "model.pt")
    again = load(path)
    assert isinstance(again, StateReferencedDetector) and isinstance(again.base, MahalanobisDetector)
    np.testing.assert_allclose(again.score(batch), det.score(batch))
    assert again.thresholds == det.thresholds and again.k == 4 and again.reach == 0.9 and again.window == 6
    assert sorted(again.tasks) == ["task_right", "task_up"]

    # the command: the calib splits of a demonstrations file (here: the same windows, by stand-in)
    seen = {}

    def fake_splits(path, window, stride, tasks=None, pad_start=False):
        seen.update(window=window, pad_start=pad_start, tasks=tasks)
        return {"calib1": calib1, "calib2": calib2}

    monkeypatch.setattr(training, "open_splits", fake_splits)
    args = [
        "reference",
        "--detector",
        str(tmp_path / "base"),
        "--data",
        "demos.h5",
        "--k",
        "4",
        "--alpha",
        "0.25",
    ]
    assert main([*args, "--out", str(tmp_path / "cmd")]) == 0
    assert seen == {"window": 6, "pad_start": True, "tasks": ["task_right", "task_up"]}
    made = load(tmp_path / "cmd" / "model.pt")
    np.testing.assert_allclose(made.score(batch), det.score(batch))
    assert made.thresholds == pytest.approx(det.thresholds)


def test_bad_input_is_refused(toy_windows):
    windows = toy_windows(window=6)
    base = KNNDetector(k=2).fit(windows)
    for k in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match=f"k must be a positive int .*got {k!r}"):
            StateReferencedDetector(base, k=k)
    with pytest.raises(TypeError, match="base must be a Detector; got str"):
        StateReferencedDetector("runs/knn")
    det = StateReferencedDetector(base, k=2)
    with pytest.raises(RuntimeError, match="no reference yet: call calibrate"):
        det.score(windows.get_batch([0]))
    right = [i for i, t in enumerate(windows.task) if t == "task_right"]
    only_right = ArrayWindowDataset(
        windows.points[right],
        windows.robot_state[right],
        ["task_right"] * len(right),
        episode=windows.episode[right],
    )
    det.calibrate(only_right, only_right, level="window", pooled=False)
    with pytest.raises(
        KeyError, match=r"no reference windows for task 'task_up'; referenced tasks: \['task_right'\]"
    ):
        det.score({**windows.get_batch([0]), "task": ["task_up"]})
    only = ArrayWindowDataset(
        windows.points[:5], windows.robot_state[:5], ["task_right"] * 5, episode=np.zeros(5)
    )
    other = ArrayWindowDataset(
        windows.points[5:9], windows.robot_state[5:9], ["task_up"] * 4, episode=np.ones(4)
    )
    with pytest.raises(
        ValueError, match="at least two episodes of a task; episode 's1/0' is its task's only one"
    ):
        StateReferencedDetector(base, k=2).calibrate(only, other)
    with pytest.raises(
        ValueError, match=r"both splits; only in S1: \['task_right'\], only in S2: \['task_up'\]"
    ):
        StateReferencedDetector(base, k=2).calibrate(only, other, pooled=False)
    with pytest.raises(ValueError, match="level='nope'; expected 'episode' or 'window'"):
        det.calibrate(windows, windows, level="nope")


def test_in_the_monitor_its_score_is_the_monitors_and_a_jump_is_caught():
    from monitor_standins import Jump

    from rcnf_gym.wrappers import RCNFMonitorWrapper

    rng = np.random.default_rng(0)

    def normal_episode(seed):  # Jump's frames without the jump, with a little noise on the points
        env = Jump(jump_at=10**6, length=12)
        frames = [env.reset(seed=seed)[0]] + [env.step(np.zeros(7))[0] for _ in range(11)]
        points = np.stack([f["points"] for f in frames]) + rng.normal(0, 0.01, (12, 4, 2))
        states = np.stack([f["robot_state"] for f in frames])
        return {"points": points, "robot_state": states, "task": "TASK_A", "episode": seed}

    def windows(seeds):
        return ArrayWindowDataset.from_episodes([normal_episode(s) for s in seeds], window=4, pad_start=True)

    det = StateReferencedDetector(KNNDetector(k=2).fit(windows(range(4))), k=3)
    det.calibrate(windows([4, 5, 6]), windows([7, 8, 9]), level="window", alpha=0.1)
    env = RCNFMonitorWrapper(Jump(jump_at=6, length=12), det)
    frames, infos = [], []
    obs, info = env.reset(seed=0)
    for _ in range(9):
        frames.append(obs)
        infos.append(info)
        obs, *_, info = env.step(np.zeros(7))
    assert [i["anomaly_detected"] for i in infos].index(True) == 6  # the jump's frame
    last = {
        "points": np.stack([f["points"] for f in frames[-4:]])[None],
        "robot_state": np.stack([f["robot_state"] for f in frames[-4:]])[None],
        "task": ["TASK_A"],
    }
    assert infos[-1]["anomaly_score"] == pytest.approx(float(det.score(last)[0]))
    assert infos[-1]["anomaly_threshold"] == det.thresholds["TASK_A"]


def test_calibrated_settings_score_the_base_once_and_equal_calibrate(monkeypatch):
    from rcnf_gym.detectors.state_reference import calibrated_settings

    rng = np.random.default_rng(3)

    def windows(n_episodes, seed):
        r = np.random.default_rng(seed)
        n = 8 * n_episodes
        return phase_windows(r.choice([0.0, 10.0], n), r.normal(0, 0.1, n), np.arange(n) // 8, rng)

    s1, s2, probe = windows(3, 1), windows(3, 2), windows(1, 3).get_batch(list(range(8)))
    base = PhaseScore()
    settings = [(1, None), (3, 0.5), (5, 0.9)]
    one_by_one = []
    for k, reach in settings:
        det = StateReferencedDetector(base, k=k, reach=reach)
        det.calibrate(s1, s2, alpha=0.2)
        one_by_one.append(det)
    calls = []
    score_windows = base._score_windows
    monkeypatch.setattr(base, "_score_windows", lambda *a, **kw: calls.append(1) or score_windows(*a, **kw))
    together = list(calibrated_settings(base, s1, s2, settings, alpha=0.2))
    assert len(calls) == 2  # calib1 and calib2, once for all three settings
    assert [(d.k, d.reach) for d in together] == settings
    for alone, det in zip(one_by_one, together, strict=True):
        assert det.thresholds == pytest.approx(alone.thresholds)
        assert det.calibration == alone.calibration
        np.testing.assert_allclose(det.score(probe), alone.score(probe))
    assert len({round(d.thresholds["a"], 9) for d in together}) > 1  # the settings do differ
    with pytest.raises(ValueError, match="k must be a positive int"):
        next(calibrated_settings(base, s1, s2, [(1, None), (0, None)]))
    assert len(calls) == 2  # a bad setting is refused before the base scores

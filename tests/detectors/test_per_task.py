"""PerTaskDetector: routing by task, calibration, checkpoints, the ``combine`` command, bad members."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rcnf_gym.cli import main
from rcnf_gym.data.windows import ArrayWindowDataset
from rcnf_gym.detectors import load
from rcnf_gym.detectors.baselines import KNNDetector, MahalanobisDetector
from rcnf_gym.detectors.per_task import PerTaskDetector
from rcnf_gym.detectors.rcnf import RCNFDetector

ANGLES = {"task_right": 0.0, "task_up": np.pi / 2}
PROMPTS = {"task_right": "move the objects right", "task_up": "move the objects up"}


@pytest.fixture
def windows(make_toy_episodes):
    """``make(seed, tasks=both, n_episodes=2)``: windows (T=6, N=8) of toy episodes of ``tasks``."""

    def make(seed: int, tasks=tuple(ANGLES), n_episodes: int = 2) -> ArrayWindowDataset:
        eps = make_toy_episodes(ANGLES, n_episodes, 16, 8, seed)
        eps = [e for e in eps if e["task"] in tasks]
        return ArrayWindowDataset.from_episodes(eps, window=6, prompts={t: PROMPTS[t] for t in tasks})

    return make


@pytest.fixture
def members(windows):
    return {
        "right": KNNDetector(k=3).fit(windows(0, ["task_right"], 4)),
        "up": MahalanobisDetector().fit(windows(0, ["task_up"], 4)),
    }


def test_each_window_is_scored_by_its_tasks_member(members, windows):
    det = PerTaskDetector(members)
    mixed = windows(7)
    batch = mixed.get_batch(np.arange(len(mixed))[::-1])  # tasks interleaved, out of order
    scores = det.score(batch)
    for name, task in (("right", "task_right"), ("up", "task_up")):
        rows = np.flatnonzero(np.asarray(batch["task"]) == task)
        sub = {k: (v[rows] if hasattr(v, "shape") else [v[i] for i in rows]) for k, v in batch.items()}
        np.testing.assert_array_equal(scores[rows], members[name].score(sub))
    tensors = {
        **batch,
        "points": torch.as_tensor(batch["points"]),
        "robot_state": torch.as_tensor(batch["robot_state"]),
    }
    np.testing.assert_allclose(det.score(tensors), scores, rtol=1e-6)
    # the same window judged by the other task's member scores far higher
    swapped = {**batch, "task": ["task_up" if t == "task_right" else "task_right" for t in batch["task"]]}
    assert np.median(det.score(swapped)) > 10 * np.median(scores)
    assert det.resolve_task("Move the objects up") == "task_up"
    assert det.member("move the objects right") is members["right"]
    with pytest.raises(KeyError, match="unknown task 'stack_cups'.*task_right"):
        det.score({**batch, "task": ["stack_cups"] * len(batch["task"])})


def test_calibration_matches_the_members_own(members, windows):
    det = PerTaskDetector(members)
    th = det.calibrate(windows(11, n_episodes=3), windows(12, n_episodes=3), alpha=0.2)
    for name, task in (("right", "task_right"), ("up", "task_up")):
        own = members[name].calibrate(windows(11, [task], 3), windows(12, [task], 3), alpha=0.2)
        assert th[task] == pytest.approx(own[task])
    assert det.threshold("move the objects up") == th["task_up"]


def test_checkpoint_round_trip_and_the_combine_command(members, windows, tmp_path):
    for name, m in members.items():
        m.thresholds = {m.tasks[0]: 1.5 + len(name)}  # right: 6.5, up: 3.5
        m.save(tmp_path / name / "model.pt")
    assert (
        main(
            [
                "combine",
                "--detectors",
                str(tmp_path / "right"),
                str(tmp_path / "up" / "model.pt"),
                "--out",
                str(tmp_path / "both"),
            ]
        )
        == 0
    )
    det = load(tmp_path / "both" / "model.pt")
    assert isinstance(det, PerTaskDetector) and sorted(det.members) == ["right", "up"]
    assert det.thresholds == {"task_right": 6.5, "task_up": 3.5}
    mixed = windows(3)
    batch = mixed.get_batch(np.arange(len(mixed)))
    np.testing.assert_allclose(det.score(batch), PerTaskDetector(members).score(batch))
    assert det.window == 6
    (tmp_path / "other" / "up").mkdir(parents=True)
    members["up"].save(tmp_path / "other" / "up" / "model.pt")
    with pytest.raises(ValueError, match="task 'task_up' is known to two members, 'up' and '.*other/up'"):
        main(
            [
                "combine",
                "--detectors",
                str(tmp_path / "up"),
                str(tmp_path / "other" / "up"),
                "--out",
                str(tmp_path / "x"),
            ]
        )


def test_rcnf_members(windows):
    det = PerTaskDetector(
        {
            t: RCNFDetector(window=6, num_points=8, flow_steps=1, hidden=8).fit(
                windows(0, [t]), epochs=1, progress=False
            )
            for t in ANGLES
        }
    )
    data = windows(5)
    batch = data.get_batch([0, 1])
    np.testing.assert_allclose(det.score(batch), det.members[batch["task"][0]].score(batch), rtol=1e-6)
    assert det.to_bytes()  # RC-NF members travel as one checkpoint too


def test_bad_members_are_refused(members, windows):
    with pytest.raises(ValueError, match="at least one member"):
        PerTaskDetector({})
    with pytest.raises(TypeError, match="member 'x' is a str"):
        PerTaskDetector({"x": "runs/rcnf"})
    with pytest.raises(ValueError, match="task 'task_right' is known to two members"):
        PerTaskDetector({**members, "again": KNNDetector(k=3).fit(windows(1, ["task_right"]))})
    other_window = ArrayWindowDataset.from_episodes(
        [{"points": np.zeros((10, 8, 2)), "robot_state": np.zeros((10, 16)), "task": "task_other"}], window=4
    )
    with pytest.raises(ValueError, match="different window lengths"):
        PerTaskDetector({**members, "short": KNNDetector(k=3).fit(other_window)})

    class Banded(KNNDetector):
        def threshold_at(self, task, t):
            return 0.0

    with pytest.raises(ValueError, match="time-varying threshold"):
        PerTaskDetector({"b": Banded(k=3).fit(windows(0, ["task_up"]))})
    with pytest.raises(NotImplementedError, match="rcnf-gym train --tasks"):
        PerTaskDetector(members).fit(windows(0))


def test_a_vector_monitor_sends_each_sub_env_to_its_tasks_member():
    import gymnasium as gym
    from monitor_standins import Jump

    from rcnf_gym.wrappers import RCNFMonitorWrapper, VectorRCNFMonitor

    rng = np.random.default_rng(0)
    members = {}
    for task in ("TASK_A", "TASK_B"):
        data = ArrayWindowDataset(rng.normal(size=(30, 4, 4, 2)), rng.normal(size=(30, 4, 16)), [task] * 30)
        members[task] = KNNDetector(k=3).fit(data)
        members[task].thresholds = {task: 1.0 if task == "TASK_A" else 2.0}
    det = PerTaskDetector(members)
    vec = VectorRCNFMonitor(
        gym.vector.SyncVectorEnv([lambda: Jump(task="TASK_A"), lambda: Jump(task="TASK_B")]), det
    )
    alone = [RCNFMonitorWrapper(Jump(task=t), members[t]) for t in ("TASK_A", "TASK_B")]
    _, info = vec.reset(seed=0)
    solo = [env.reset(seed=0)[1] for env in alone]
    for _ in range(8):
        np.testing.assert_allclose(info["anomaly_score"], [i["anomaly_score"] for i in solo])
        np.testing.assert_array_equal(info["anomaly_threshold"], [1.0, 2.0])
        _, _, _, _, info = vec.step(np.zeros((2, 7), np.float32))
        solo = [env.step(np.zeros(7, np.float32))[4] for env in alone]

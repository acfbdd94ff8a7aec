"""FailDetect (logpZO): interface, behaviour on shifted windows, checkpoints, the functional band."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch
from sklearn.metrics import roc_auc_score

from rcnf_gym.data.windows import ArrayWindowDataset
from rcnf_gym.detectors import CheckpointError, load
from rcnf_gym.detectors.faildetect.band import FunctionalBand, fit_band, group_trajectories, task_bands
from rcnf_gym.detectors.faildetect.config import FailDetectConfig
from rcnf_gym.detectors.faildetect.detector import FailDetectDetector
from rcnf_gym.detectors.faildetect.unet import ConditionalUnet1D

TASKS = {"task_right": 0.0, "task_up": np.pi / 2}
PROMPTS = {"task_right": "move the objects right", "task_up": "move the objects up"}
SMALL = dict(window=6, num_points=8, down_dims=(16, 32), step_embed_dim=16, task_dim=4)


def windows(make_toy_episodes, n_episodes: int, seed: int) -> ArrayWindowDataset:
    eps = make_toy_episodes(TASKS, n_episodes, 16, 8, seed)
    return ArrayWindowDataset.from_episodes(eps, window=6, prompts=PROMPTS)


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One torch thread: on a busy 2-core machine two threads make these tiny models ~20x slower."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


@pytest.fixture(scope="module")
def data():
    """Toy splits of the two tasks (conftest's episodes; loaded by path: a module-scoped fixture)."""
    spec = importlib.util.spec_from_file_location("toy_conftest", Path(__file__).parent / "conftest.py")
    toy = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(toy)
    return {
        name: windows(toy.toy_episodes, n, seed)
        for name, n, seed in (
            ("train", 6, 0),
            ("val", 1, 4),
            ("test", 2, 5),
            ("calib1", 3, 6),
            ("calib2", 4, 7),
        )
    }


@pytest.fixture(scope="module")
def detector(data):
    det = FailDetectDetector(**SMALL)
    det.fit(data["train"], data["val"], epochs=40, batch_size=32, lr=5e-3, progress=False)
    det.calibrate(data["calib1"], data["calib2"], alpha=0.2)
    return det


def test_score_shape_dtype_and_repeatability(detector, data):
    batch = data["test"].get_batch(np.arange(5))
    s = detector.score(batch)
    assert s.shape == (5,) and s.dtype == np.float64 and np.isfinite(s).all() and (s >= 0).all()
    np.testing.assert_array_equal(s, detector.score(batch))
    torch_batch = {**batch, "points": torch.as_tensor(batch["points"])}
    np.testing.assert_allclose(detector.score(torch_batch), s, rtol=1e-6)
    assert len(detector.history) == 40 and detector.history[-1]["val_loss"] is not None
    assert detector.history[-1]["train_loss"] < detector.history[0]["train_loss"]


def test_shifted_windows_score_higher(detector, data):
    batch = data["test"].get_batch(np.arange(len(data["test"])))
    normal = detector.score(batch)
    shifted = detector.score({**batch, "points": batch["points"] + 0.3})
    auc = roc_auc_score(np.r_[np.zeros(len(normal)), np.ones(len(shifted))], np.r_[normal, shifted])
    assert auc > 0.8, f"shifted points should look anomalous: AUC {auc:.3f}"
    assert np.median(shifted) > np.median(normal)


def test_band_is_calibrated_per_task_and_time(detector, data):
    assert set(detector.thresholds) == set(TASKS)
    assert detector.calibration["method"] == "functional_band" and detector.calibration["alpha"] == 0.2
    for task in TASKS:
        band = detector.band(task)
        assert detector.threshold(task) == pytest.approx(band.upper.max())
        assert band.t[0] == 5  # first window ends at frame T-1
        levels = detector.threshold_at(task, np.arange(0, 40))
        assert levels.shape == (40,) and levels.max() <= detector.threshold(task)
        assert detector.threshold_at(task, 0) == levels[0] == band.upper[0]  # before the grid: first level
        assert detector.threshold_at(task, 1000) == band.upper[-1]  # after it: the last level
    assert detector.threshold_at("move the objects up", 7) == detector.threshold_at("task_up", 7)


def test_save_load_reproduces_scores_and_band(detector, data, tmp_path):
    path = detector.save(tmp_path / "fd.pt")
    back = load(path)
    assert isinstance(back, FailDetectDetector) and back.config == detector.config
    batch = data["test"].get_batch(np.arange(len(data["test"])))
    np.testing.assert_array_equal(back.score(batch), detector.score(batch))
    assert back.thresholds == detector.thresholds and back.history == detector.history
    t = np.arange(0, 30)
    for task in TASKS:
        np.testing.assert_array_equal(back.threshold_at(task, t), detector.threshold_at(task, t))
    assert FailDetectDetector.load(path).tasks == ["task_right", "task_up"]


def test_wrong_kind_and_damaged_files(detector, tmp_path):
    from rcnf_gym.detectors.baselines import KNNDetector

    path = detector.save(tmp_path / "fd.pt")
    with pytest.raises(CheckpointError, match="is a 'faildetect' checkpoint, not 'knn'"):
        KNNDetector.load(path)
    data = path.read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupt or truncated"):
        load(tmp_path / "cut.pt")
    with pytest.raises(FileNotFoundError):
        load(tmp_path / "none.pt")


def test_bad_windows_raise_clear_errors(detector, data):
    batch = data["test"].get_batch([0, 1])
    with pytest.raises(ValueError, match=r"points must have shape \(B, T=6, N=8, 2\)"):
        detector.score({**batch, "points": batch["points"][:, :5]})
    with pytest.raises(ValueError, match="a single window"):
        detector.score({**batch, "points": batch["points"][0]})
    bad = batch["robot_state"].copy()
    bad[1, 2, 3] = np.nan
    with pytest.raises(ValueError, match=r"robot_state must be finite; found nan at index \(1, 2, 3\)"):
        detector.score({**batch, "robot_state": bad})
    with pytest.raises(KeyError, match="unknown task 'fly'"):
        detector.score({**batch, "task": ["fly", "task_up"]})
    with pytest.raises(RuntimeError, match="not fitted"):
        FailDetectDetector(**SMALL).score(batch)
    with pytest.raises(RuntimeError, match="no band yet"):
        FailDetectDetector.from_checkpoint({**detector.checkpoint(), "calibration": {}}).threshold_at(
            "task_up", 5
        )


def test_band_by_hand():
    t = np.array([0, 1])
    s1 = [(t, np.array([1.0, 2.0])), (t, np.array([3.0, 4.0])), (t, np.array([2.0, 3.0]))]
    s2 = [(t, np.array([2.0, 5.0])), (t, np.array([3.0, 3.0])), (t, np.array([1.0, 1.0]))]
    # mean (2, 3); |dev| rows (1, 1), (1, 1), (0, 0), sup 1, 1, 0; alpha 0.5: rank ceil(4 * .5) = 2 -> gamma 1,
    # all kept -> modulation (1, 1). S2 scores max(s - mean): 2, 1, -1 -> 2nd smallest = 1.
    band = fit_band(s1, s2, alpha=0.5)
    np.testing.assert_allclose(band.mean, [2.0, 3.0])
    np.testing.assert_allclose(band.modulation, [1.0, 1.0], atol=1e-7)
    assert band.width == pytest.approx(1.0)
    np.testing.assert_allclose(band.upper, [3.0, 4.0], atol=1e-7)
    # an outlying S1 curve is left out of the modulation: 4 curves, alpha 0.5 -> rank ceil(2.5) = 3
    s1_out = [*s1, (t, np.array([2.0, 13.0]))]  # mean (2, 5.5); sups 3.5, 1.5, 2.5, 7.5 -> gamma 3.5
    band = fit_band(s1_out, s2, alpha=0.5)
    np.testing.assert_allclose(band.mean, [2.0, 5.5])
    np.testing.assert_allclose(band.modulation, [1.0, 3.5], atol=1e-7)  # from curves 1-3 only


def test_band_grid_support_and_step_function():
    long = (np.arange(0, 10, 2), np.arange(5.0))
    short = [(np.array([0, 2]), np.array([0.0, 1.0])) for _ in range(3)]
    band = fit_band([long, *short], [long, *short], alpha=0.5)
    assert band.t.tolist() == [0, 2]  # frames 4-8 are reached by 1 of 4 episodes only (< half)
    assert band.level([0, 1, 2, 3, 9]).tolist() == [band.upper[0]] * 2 + [band.upper[1]] * 3
    back = FunctionalBand.from_dict(band.to_dict())
    np.testing.assert_array_equal(back.upper, band.upper)
    one = fit_band([short[0]], [short[1]], alpha=0.5)  # one S1 curve: floor, not a division by zero
    assert np.isfinite(one.upper).all()


def test_band_inputs_are_checked():
    with pytest.raises(ValueError, match="same frame"):
        group_trajectories([1.0, 2.0], ["a", "a"], [0, 0], [3, 3])
    with pytest.raises(ValueError, match="differ in length"):
        group_trajectories([1.0], ["a", "a"], [0, 0], [3, 4])
    curves = group_trajectories([3.0, 1.0, 2.0], ["a", "a", "b"], [0, 0, 1], [4, 3, 3])
    assert curves["a"][0][0].tolist() == [3, 4] and curves["a"][0][1].tolist() == [1.0, 3.0]
    with pytest.raises(ValueError, match=r"only in S1: \['b'\]"):
        task_bands(curves, {"a": curves["a"]})
    with pytest.raises(ValueError, match="alpha"):
        fit_band(curves["a"], curves["a"], alpha=1.5)


def test_calibration_needs_episode_and_frame(detector):
    class Bare:
        tasks = ["task_up"]

        def __len__(self):
            return 2

        def __getitem__(self, i):
            return {"points": np.zeros((6, 8, 2)), "robot_state": np.zeros((6, 16)), "task": "task_up"}

    with pytest.raises(ValueError, match="needs each window's 'episode' and 't'"):
        detector.score_episodes(Bare())


def test_training_is_seeded(data):
    small = ArrayWindowDataset(*(getattr(data["train"], k)[:24] for k in ("points", "robot_state", "task")))
    kw = dict(window=6, num_points=8, down_dims=(8,), step_embed_dim=8, task_dim=0)
    a = FailDetectDetector(**kw).fit(small, epochs=2, batch_size=8, progress=False)
    b = FailDetectDetector(**kw).fit(small, epochs=2, batch_size=8, progress=False)
    batch = small.get_batch(np.arange(4))
    np.testing.assert_array_equal(a.score(batch), b.score(batch))
    assert a.model.task_embedding is None  # task_dim=0: observation only, as FailDetect itself


def test_unet_and_config_validation():
    net = ConditionalUnet1D(input_dim=5, global_cond_dim=3, down_dims=(8, 16, 32), step_embed_dim=8)
    out = net(torch.randn(2, 8, 5), torch.tensor([0, 50]), torch.randn(2, 3))
    assert out.shape == (2, 8, 5)
    with pytest.raises(ValueError, match="multiple of 4"):
        net(torch.randn(2, 6, 5), torch.tensor([0, 0]), torch.randn(2, 3))
    assert FailDetectConfig(window=6, num_points=8).padded_window == 8
    assert FailDetectConfig.from_dict(FailDetectConfig().to_dict()) == FailDetectConfig()
    with pytest.raises(ValueError, match="multiples of n_groups"):
        FailDetectConfig(down_dims=(12, 24))
    with pytest.raises(ValueError, match="newer rcnf-gym"):
        FailDetectConfig.from_dict({**FailDetectConfig().to_dict(), "future": 1})

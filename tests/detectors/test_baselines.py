"""Mahalanobis and k-NN baselines, and ``train --kind`` (and its deprecated alias ``train-baseline``) for all three kinds."""

from __future__ import annotations

import subprocess
import sys
import types

import numpy as np
import pytest
from sklearn.covariance import LedoitWolf
from sklearn.metrics import roc_auc_score

from rcnf_gym.cli import build_parser
from rcnf_gym.detectors import CheckpointError, load
from rcnf_gym.detectors.baselines import (
    KNN_CHUNK,
    KNNDetector,
    MahalanobisDetector,
    knn_mean_distance,
    window_features,
)
from rcnf_gym.errors import MissingFileError

KINDS = [MahalanobisDetector, KNNDetector]


@pytest.fixture
def splits(toy_windows):
    return {
        "train": toy_windows(n_episodes=6, seed=0),
        "val": toy_windows(n_episodes=1, seed=1),
        "calib1": toy_windows(n_episodes=3, seed=2),
        "calib2": toy_windows(n_episodes=3, seed=3),
        "test": toy_windows(n_episodes=2, seed=4),
    }


def test_features_by_hand():
    pts = np.zeros((1, 3, 2, 2))
    pts[0, 1] += [1.0, 0.0]  # both points move right by 1, then up by 2 (point 0) and 4 (point 1)
    pts[0, 2] = pts[0, 1] + [[0.0, 2.0], [0.0, 4.0]]
    rs = np.arange(48.0).reshape(1, 3, 16)
    f = window_features({"points": pts, "robot_state": rs, "task": ["a"]})
    np.testing.assert_array_equal(f[0, :4], [1.0, 2.0, 1.0, 4.0])  # last frame's points
    np.testing.assert_array_equal(f[0, 4:20], rs[0, -1])
    np.testing.assert_array_equal(f[0, 20:], [1.0, 0.0, 0.0, 3.0])  # mean motion per step


@pytest.mark.parametrize("cls", KINDS)
def test_interface_and_behaviour(cls, splits):
    det = cls().fit(splits["train"])
    test = splits["test"]
    batch = test.get_batch(np.arange(len(test)))
    s = det.score(batch)
    assert s.shape == (len(test),) and s.dtype == np.float64 and np.isfinite(s).all() and (s >= 0).all()
    shifted = det.score({**batch, "points": batch["points"] + 0.3})
    swapped = det.score(
        {**batch, "task": ["task_up" if t == "task_right" else "task_right" for t in batch["task"]]}
    )
    labels = np.r_[np.zeros(len(s)), np.ones(len(s))]
    assert roc_auc_score(labels, np.r_[s, shifted]) > 0.9  # displaced objects
    assert roc_auc_score(labels, np.r_[s, swapped]) > 0.9  # right motion, wrong task
    assert det.resolve_task("move the objects up") == "task_up" and det.tasks == ["task_right", "task_up"]
    th = det.calibrate(splits["calib1"], splits["calib2"], alpha=0.25)
    assert set(th) == {"task_right", "task_up"} and det.threshold("task_up") == th["task_up"]


def test_calibrate_per_episode_or_per_window(splits):
    from rcnf_gym.detectors.calibration import task_thresholds

    det = MahalanobisDetector().fit(splits["train"])
    s1, s2 = splits["calib1"], splits["calib2"]
    sc1, t1 = det.score_dataset(s1)
    sc2, t2 = det.score_dataset(s2)
    by_episode = det.calibrate(s1, s2, alpha=0.25, pooled=False)  # the paper's split use
    assert det.calibration["level"] == "episode" and det.calibration["n_episodes"] == len(set(s2.episode))
    assert by_episode == task_thresholds(sc1, t1, sc2, t2, alpha=0.25, episodes_s2=s2.episode)
    by_window = det.calibrate(s1, s2, alpha=0.25, level="window", pooled=False)
    assert by_window == task_thresholds(sc1, t1, sc2, t2, alpha=0.25)
    assert all(by_window[k] < by_episode[k] for k in by_window)


def test_pooled_calibration_is_the_quantile_of_both_splits_episode_maxima(splits):
    from rcnf_gym.detectors.calibration import conformal_quantile

    det = MahalanobisDetector().fit(splits["train"])
    s1, s2 = splits["calib1"], splits["calib2"]
    pooled = det.calibrate(s1, s2, alpha=0.25)  # the default
    assert det.calibration["pooled"] and det.calibration["n_episodes"] == len(set(s1.episode)) + len(
        set(s2.episode)
    )
    for task in pooled:  # mu_T cancels: the threshold is the quantile of the episodes' largest scores
        maxima = []
        for split in (s1, s2):
            sc, tasks = det.score_dataset(split)
            ep = np.asarray(split.episode)
            mine = np.asarray(tasks) == task
            maxima += [sc[mine & (ep == e)].max() for e in np.unique(ep[mine])]
        assert pooled[task] == pytest.approx(conformal_quantile(maxima, 0.75), abs=1e-9)
    assert det.calibrate(s2, s1, alpha=0.25) == pytest.approx(pooled)  # which split is S1 no longer matters
    by_window = det.calibrate(s1, s2, alpha=0.25, level="window")
    assert all(by_window[k] < pooled[k] for k in pooled)
    with pytest.raises(ValueError, match="level='frame'; expected 'episode' or 'window'"):
        det.calibrate(s1, s2, level="frame")
    with pytest.raises(ValueError, match="level='frame'; expected 'episode' or 'window'"):
        det.calibrate(s1, s2, level="frame")


@pytest.mark.parametrize("cls", KINDS)
def test_save_load_is_exact_and_errors_are_clear(cls, splits, tmp_path):
    det = cls().fit(splits["train"])
    det.calibrate(splits["calib1"], splits["calib2"], alpha=0.25)
    path = det.save(tmp_path / "m.pt")
    back = load(path)
    assert type(back) is cls and vars(back.config) == vars(det.config)
    batch = splits["test"].get_batch(np.arange(len(splits["test"])))
    np.testing.assert_array_equal(back.score(batch), det.score(batch))
    assert back.thresholds == det.thresholds
    other = KNNDetector if cls is MahalanobisDetector else MahalanobisDetector
    with pytest.raises(CheckpointError, match=f"is a '{cls.kind}' checkpoint, not '{other.kind}'"):
        other.load(path)
    data = path.read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 3])
    with pytest.raises(CheckpointError, match="corrupt or truncated"):
        load(tmp_path / "cut.pt")


@pytest.mark.parametrize("cls", KINDS)
def test_bad_windows_raise_clear_errors(cls, splits):
    det = cls().fit(splits["train"])
    batch = splits["test"].get_batch([0, 1])
    with pytest.raises(ValueError, match=r"points must have shape \(B, T=6, N=8, 2\)"):
        det.score({**batch, "points": batch["points"][:, :, :4]})
    bad = batch["points"].copy()
    bad[0, 1, 2, 1] = np.inf
    with pytest.raises(ValueError, match=r"points must be finite; found inf at index \(0, 1, 2, 1\)"):
        det.score({**batch, "points": bad})
    with pytest.raises(KeyError, match="unknown task 'fly'"):
        det.score({**batch, "task": ["task_up", "fly"]})
    with pytest.raises(RuntimeError, match="not fitted"):
        cls().score(batch)
    with pytest.raises(TypeError, match="takes no options"):
        cls().fit(splits["train"], epochs=3)


def test_mahalanobis_matches_sklearn(splits):
    det = MahalanobisDetector().fit(splits["train"])
    train = splits["train"]
    z = (window_features(train.get_batch(np.arange(len(train)))) - det.mean) / det.std
    up = np.array(train.task) == "task_up"
    ref = LedoitWolf().fit(z[up])
    test = splits["test"].get_batch(np.flatnonzero(np.array(splits["test"].task) == "task_up"))
    zt = (window_features(test) - det.mean) / det.std
    np.testing.assert_allclose(det.score(test), ref.mahalanobis(zt), rtol=1e-9)


def test_knn_by_hand_and_subsample(splits):
    det = KNNDetector(k=2, max_reference=10, seed=3).fit(splits["train"])
    ref = det.models["task_right"]["reference"]
    assert ref.shape[0] == 10  # 66 training windows of the task, subsampled
    test = splits["test"].get_batch(np.flatnonzero(np.array(splits["test"].task) == "task_right"))
    zt = (window_features(test) - det.mean) / det.std
    d = np.sort(np.linalg.norm(zt[:, None] - ref[None], axis=-1), axis=1)[:, :2].mean(axis=1)
    np.testing.assert_allclose(det.score(test), d, rtol=1e-9)
    with pytest.raises(ValueError, match="k and max_reference must be >= 1"):
        KNNDetector(k=0)


@pytest.mark.parametrize("k", [1, 5, 40])
def test_knn_search_is_exact_and_does_not_depend_on_the_batch(k):
    from sklearn.neighbors import NearestNeighbors

    rng = np.random.default_rng(k)
    ref = rng.normal(size=(40, 30)) * rng.uniform(0.1, 10.0, size=30)  # k=40: the whole reference
    queries = np.concatenate([rng.normal(size=(KNN_CHUNK + 7, 30)), ref[:3]])  # spans two chunks
    exact = np.sort(np.linalg.norm(queries[:, None] - ref[None], axis=-1), axis=1)[:, :k].mean(axis=1)
    batched = knn_mean_distance(queries, ref, k)
    np.testing.assert_allclose(batched, exact, rtol=1e-12)
    assert knn_mean_distance(ref[:1], ref, 1)[0] == 0.0  # a query on a reference row is at 0
    # sklearn (its distances go through |q|^2 - 2q.r + |r|^2, so a query on a reference row is ~1e-7 off)
    sklearn = NearestNeighbors(n_neighbors=k).fit(ref).kneighbors(queries)[0].mean(axis=1)
    np.testing.assert_allclose(batched, sklearn, rtol=1e-9, atol=1e-6)
    one_by_one = np.concatenate([knn_mean_distance(q[None], ref, k) for q in queries])
    np.testing.assert_array_equal(one_by_one, batched)
    # k beyond the reference means all of it
    np.testing.assert_array_equal(knn_mean_distance(queries, ref, 100), knn_mean_distance(queries, ref, 40))


def test_light_imports():
    code = (
        "import sys, rcnf_gym.detectors, rcnf_gym.detectors.baselines, rcnf_gym.detectors.training\n"
        "import rcnf_gym.detectors.faildetect.band, rcnf_gym.detectors.faildetect.config\n"
        "print(sorted(m for m in ('torch', 'sklearn') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.fixture
def one_thread():
    """One torch thread (two are ~20x slower for tiny models on a busy 2-core machine)."""
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


@pytest.fixture
def demos(monkeypatch, splits, tmp_path):
    """A stand-in for rcnf_gym.data.demos whose open_window_splits records its arguments."""
    calls = []

    def open_window_splits(path, window, stride, tasks=None, pad_start=False):
        calls.append((str(path), window, stride, tasks))
        return {k: v for k, v in splits.items() if k != "test"}

    module = types.ModuleType("rcnf_gym.data.demos")
    module.open_window_splits = open_window_splits
    monkeypatch.setitem(sys.modules, "rcnf_gym.data.demos", module)
    path = tmp_path / "demos.h5"
    path.write_bytes(b"")
    return path, calls


@pytest.mark.parametrize("kind", ["faildetect", "mahalanobis", "knn"])
def test_train_baseline_command(kind, demos, tmp_path, capsys, one_thread):
    data, calls = demos
    parser = build_parser()
    out = tmp_path / kind
    argv = ["train", "--kind", kind, "--data", str(data), "--out", str(out), "--window", "6",
            "--no-progress", "--alpha", "0.25"]  # fmt: skip
    if kind == "faildetect":  # its own flags; another kind refuses them
        argv += ["--epochs", "1", "--batch-size", "64", "--down-dims", "8", "16", "--task-dim", "2"]
    args = parser.parse_args(argv)
    assert args.func(args) == 0
    assert calls == [(str(data), 6, 1, None)]
    det = load(out / "model.pt")
    assert det.kind == kind and set(det.thresholds) == {"task_right", "task_up"}
    assert det.calibration["alpha"] == 0.25
    printed = capsys.readouterr().out
    assert "thresholds (alpha=0.25" in printed and "ms per window seen" in printed
    if kind == "faildetect":
        assert det.config.down_dims == (8, 16) and (out / "history.json").is_file()
        assert det.threshold_at("task_up", 9) <= det.threshold("task_up")
    with pytest.raises(MissingFileError, match="none.h5: no such file; expected a demonstrations file"):
        args.data = tmp_path / "none.h5"
        args.func(args)


@pytest.mark.parametrize(
    "name",
    [
        "rcnf_gym.detectors.baselines",
        "rcnf_gym.detectors.training",
        "rcnf_gym.detectors.faildetect.band",
        "rcnf_gym.detectors.faildetect.config",
        "rcnf_gym.detectors.faildetect.unet",
        "rcnf_gym.detectors.faildetect.detector",
    ],
)
def test_docstring_examples(name, one_thread):
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0

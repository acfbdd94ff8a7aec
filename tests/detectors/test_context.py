"""The context monitor (``kind="context"``): its features by hand, that it sees a stall the short
window does not, its checkpoint, its errors and ``train --kind context`` on padded windows."""

from __future__ import annotations

import doctest
import sys
import types

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from rcnf_gym.cli import build_parser
from rcnf_gym.data.windows import ArrayWindowDataset
from rcnf_gym.detectors import load
from rcnf_gym.detectors.baselines import KNNDetector, window_features
from rcnf_gym.detectors.context import (
    ContextKNNDetector,
    context_features,
    context_scales,
    point_mean,
    still_frames,
)
from rcnf_gym.errors import BadValueError

WINDOW, SHORT, LENGTH = 16, 4, 60


def _episode(rng: np.random.Generator, stall: tuple[int, int] | None = None) -> dict:
    """An arm that moves 5 mm a step along x and pauses for 3 frames every 10 (the expert's short
    pauses); with ``stall`` it also holds still from ``stall[0]`` for ``stall[1]`` frames."""
    speed = np.full(LENGTH, 0.005)
    speed[np.arange(LENGTH) % 10 < 3] = 0.0
    if stall is not None:
        speed[stall[0] : stall[0] + stall[1]] = 0.0
    x = np.cumsum(speed)
    state = rng.normal(0, 1e-5, (LENGTH, 16))
    state[:, :10] += x[:, None] * np.linspace(0.5, 1.0, 10)  # joints and eef x follow the motion
    state[:, 15] = 1.0  # the quaternion's w: no rotation
    points = rng.normal(0, 1e-3, (LENGTH, 6, 2)) + np.stack([x, np.zeros(LENGTH)], -1)[:, None]
    return {"points": points, "robot_state": state, "task": "reach"}


def _windows(episodes, window=WINDOW):
    return ArrayWindowDataset.from_episodes(episodes, window=window, pad_start=True)


def test_still_frames_count_back_from_the_last_moving_step():
    rs = np.zeros((3, 6, 16))
    rs[..., 15] = 1.0
    rs[0, :, 9] = np.arange(6) * 0.01  # moving at every step
    rs[1, 2:, 9] = 0.01  # one move (frame 1 -> 2), then still for 3 steps
    # rs[2]: never moves: all 5 steps
    assert still_frames(rs, 0.001).tolist() == [0.0, 3.0, 5.0]
    turning = rs[2:3].copy()
    turning[0, 3:, 12:16] = [np.sin(0.05), 0, 0, np.cos(0.05)]  # a 0.1 rad turn at step 2 -> 3
    assert still_frames(turning, 0.001).tolist() == [2.0]


def test_context_features_by_hand():
    rng = np.random.default_rng(0)
    batch = _windows([_episode(rng)]).get_batch([LENGTH - 1])
    feats, short = context_features(batch, SHORT, 0.0015)
    scales = context_scales(WINDOW, SHORT)
    assert scales == (4, 8, 16)
    assert short == 2 * 6 + 16 + 2 * (SHORT - 1)
    assert feats.shape == (1, short + 9 * len(scales) + 1)
    short_only = {k: np.asarray(batch[k])[:, -SHORT:] for k in ("points", "robot_state")}
    np.testing.assert_allclose(feats[:, :short], window_features(short_only))
    eef = np.asarray(batch["robot_state"])[0, :, 9:12]
    np.testing.assert_allclose(feats[0, short : short + 3], eef[-1] - eef[-SHORT])  # net, shortest span
    last = short + 9 * (len(scales) - 1)
    np.testing.assert_allclose(feats[0, last : last + 3], eef[-1] - eef[0])  # net, whole window
    det = ContextKNNDetector(window=WINDOW, short_window=SHORT, k=2).fit(_windows([_episode(rng)]))
    assert det.short_columns == short


def test_it_sees_a_stall_that_the_short_window_does_not():
    rng = np.random.default_rng(1)
    train = _windows([_episode(rng) for _ in range(6)])
    normal = _windows([_episode(rng) for _ in range(3)])
    stalled = [_episode(rng, stall=(30, 16)) for _ in range(3)]
    # the windows that end 8-15 frames into the stall: longer than any normal pause
    late = _windows(stalled).get_batch([e * LENGTH + t for e in range(3) for t in range(38, 46)])
    normal_batch = normal.get_batch(np.arange(len(normal)))
    labels = np.r_[np.zeros(len(normal)), np.ones(len(late["task"]))]

    context = ContextKNNDetector(window=WINDOW, short_window=SHORT, k=3, context_weight=1.0).fit(train)
    auc = roc_auc_score(labels, np.r_[context.score(normal_batch), context.score(late)])
    short_knn = KNNDetector(k=3).fit(_windows([_episode(np.random.default_rng(1)) for _ in range(6)], SHORT))
    cut = {k: np.asarray(v)[:, -SHORT:] for k, v in normal_batch.items() if k in ("points", "robot_state")}
    cut_late = {k: np.asarray(v)[:, -SHORT:] for k, v in late.items() if k in ("points", "robot_state")}
    short_auc = roc_auc_score(
        labels,
        np.r_[
            short_knn.score({**cut, "task": normal_batch["task"]}),
            short_knn.score({**cut_late, "task": late["task"]}),
        ],
    )
    assert auc > 0.95 and auc > short_auc + 0.1, (auc, short_auc)


def test_save_load_is_exact(tmp_path):
    rng = np.random.default_rng(2)
    train = _windows([_episode(rng) for _ in range(4)])
    det = ContextKNNDetector(window=WINDOW, short_window=SHORT, k=2, context_weight=2.5, still_step=0.002)
    det.fit(train).calibrate(train, train, alpha=0.25)
    det.save(tmp_path / "model.pt")
    again = load(tmp_path / "model.pt")
    batch = train.get_batch(np.arange(len(train)))
    assert type(again) is ContextKNNDetector and again.thresholds == det.thresholds
    assert (again.window, again.short_window, again.context_weight, again.still_step) == (
        WINDOW,
        SHORT,
        2.5,
        0.002,
    )
    np.testing.assert_array_equal(again.score(batch), det.score(batch))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"window": 8, "short_window": 12}, "short_window: got 12, expected at most window=8"),
        ({"window": 2}, "window: got 2, expected an int >= 3"),
        ({"context_weight": 0}, "context_weight: got 0, expected a number > 0"),
        ({"still_step": -1.0}, "still_step: got -1.0, expected a number > 0"),
    ],
)
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(BadValueError, match=match):
        ContextKNNDetector(**kwargs)


def test_windows_of_another_length_are_refused():
    rng = np.random.default_rng(3)
    with pytest.raises(
        BadValueError, match="training window length: got 8, expected the detector's window=16 frames"
    ):
        ContextKNNDetector(window=WINDOW, short_window=SHORT).fit(_windows([_episode(rng)], window=8))


def test_train_kind_context_uses_padded_windows(monkeypatch, tmp_path):
    rng = np.random.default_rng(4)
    calls = []
    splits = {name: _windows([_episode(rng) for _ in range(n)]) for name, n in
              (("train", 4), ("val", 1), ("calib1", 2), ("calib2", 2))}  # fmt: skip

    def open_window_splits(path, window, stride, tasks=None, pad_start=False):
        calls.append((window, pad_start))
        return splits

    module = types.ModuleType("rcnf_gym.data.demos")
    module.open_window_splits = open_window_splits
    monkeypatch.setitem(sys.modules, "rcnf_gym.data.demos", module)
    data = tmp_path / "demos.h5"
    data.write_bytes(b"")
    argv = ["train", "--kind", "context", "--data", str(data), "--out", str(tmp_path / "ctx"), "--window",
            str(WINDOW), "--short-window", str(SHORT), "--context-weight", "3", "--k", "2", "--no-progress"]  # fmt: skip
    args = build_parser().parse_args(argv)
    assert args.func(args) == 0
    assert calls == [(WINDOW, True)]
    det = load(tmp_path / "ctx" / "model.pt")
    assert det.kind == "context" and det.context_weight == 3.0 and set(det.thresholds) == {"reach"}
    refused = build_parser().parse_args(
        ["train", "--kind", "knn", "--data", str(data), "--short-window", "4"]
    )
    with pytest.raises(Exception, match="--short-window"):
        refused.func(refused)


def test_point_mean_is_the_mean_over_the_points():
    pts = np.random.default_rng(0).normal(size=(3, 7, 64, 2))
    np.testing.assert_allclose(point_mean(pts), pts.mean(axis=2), rtol=1e-13, atol=1e-15)


def test_docstring_examples():
    import rcnf_gym.detectors.context as module

    result = doctest.testmod(module)
    assert result.attempted > 0 and result.failed == 0

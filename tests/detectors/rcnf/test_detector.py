"""RCNFDetector: scoring, input checks, calibration, checkpoints, and a behavioural check."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rcnf_gym.data.windows import ArrayWindowDataset
from rcnf_gym.detectors import load
from rcnf_gym.detectors.calibration import task_thresholds
from rcnf_gym.detectors.rcnf.detector import RCNFDetector


def _batch(ds, idx):
    return ds.get_batch(np.asarray(idx))


@pytest.fixture
def data(tiny_data):
    return tiny_data


def test_score_is_float64_per_window_and_traced_equals_eager(tiny_detector, data):
    batch = _batch(data, range(10))
    scores = tiny_detector.score(batch)
    assert scores.dtype == np.float64 and scores.shape == (10,)
    assert tiny_detector.score(_batch(data, [3]))[0] == pytest.approx(scores[3], rel=1e-5)
    eager = RCNFDetector(tiny_detector.config, jit=False)
    eager.restore(tiny_detector.checkpoint())
    np.testing.assert_allclose(eager.score(batch), scores, rtol=1e-5, atol=1e-5)


def test_without_native_a_large_batch_is_scored_eagerly_in_chunks_like_single_windows(
    tiny_detector, data, monkeypatch
):
    from rcnf_gym.detectors.rcnf import detector, point_pool

    monkeypatch.setattr(
        point_pool, "CHUNK_ELEMENTS", 3 * data[0]["points"].shape[1] * tiny_detector.config.hidden
    )
    other = tiny_detector.with_backend("onnxruntime")
    n = detector.EAGER_BATCH + 5
    assert isinstance(other.scorer(n), detector.NegLogLikelihood)  # the eager training form
    assert not isinstance(other.scorer(n - 6), detector.NegLogLikelihood)  # the inference form
    together = other.score(_batch(data, range(n)))
    one_by_one = [other.score(_batch(data, [i]))[0] for i in range(n)]
    np.testing.assert_allclose(together, one_by_one, rtol=1e-5, atol=1e-5)


def test_torch_inputs_and_prompts_score_like_numpy_and_keys(tiny_detector, data):
    batch = _batch(data, range(4))
    as_torch = {
        "points": torch.as_tensor(batch["points"]),
        "robot_state": torch.as_tensor(batch["robot_state"]),
    }
    prompts = [data.prompts[k] for k in batch["task"]]
    np.testing.assert_array_equal(
        tiny_detector.score({**as_torch, "task": prompts}), tiny_detector.score(batch)
    )


def test_save_load_reproduces_scores_exactly(tiny_detector, data, tmp_path):
    tiny_detector.thresholds = {"task_right": 1.5, "task_up": -0.5}
    try:
        path = tiny_detector.save(tmp_path / "model.pt")
        back = load(path)
        batch = _batch(data, range(0, len(data), 3))
        np.testing.assert_array_equal(back.score(batch), tiny_detector.score(batch))
        assert back.thresholds == tiny_detector.thresholds
        assert back.threshold("move the objects up") == -0.5
        assert back.tasks == ["task_right", "task_up"] and back.history == tiny_detector.history
        np.testing.assert_array_equal(back.norm.std, tiny_detector.norm.std)
        np.testing.assert_array_equal(RCNFDetector.load(path).score(batch), back.score(batch))
    finally:
        tiny_detector.thresholds = {}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda b: b.update(points=b["points"][:, :5]),
            r"points must have shape \(B, T=6, N=8, 2\); got \(2, 5, 8, 2\)",
        ),
        (
            lambda b: b.update(points=b["points"][:, :, :4]),
            r"points must have shape \(B, T=6, N=8, 2\); got \(2, 6, 4, 2\)",
        ),
        (
            lambda b: b.update(robot_state=b["robot_state"][..., :7]),
            r"robot_state must have shape \(B=2, T=6, 16\); got \(2, 6, 7\)",
        ),
        (
            lambda b: b["points"].__setitem__((1, 0, 3, 1), np.nan),
            r"points must be finite; found nan at index \(1, 0, 3, 1\)",
        ),
        (
            lambda b: b["robot_state"].__setitem__((0, 2, 0), np.inf),
            r"robot_state must be finite; found inf at index \(0, 2, 0\)",
        ),
    ],
)
def test_bad_inputs_raise_clear_errors(tiny_detector, data, change, message):
    batch = _batch(data, [0, 1])
    change(batch)
    with pytest.raises(ValueError, match=message):
        tiny_detector.score(batch)


def test_unknown_task_and_unfitted_detector(tiny_detector, data):
    batch = {**_batch(data, [0]), "task": ["open the drawer"]}
    with pytest.raises(
        KeyError, match=r"unknown task 'open the drawer'; this detector knows the tasks \['task_right'"
    ):
        tiny_detector.score(batch)
    with pytest.raises(RuntimeError, match="not fitted"):
        RCNFDetector().score(batch)


def test_calibrate_sets_upper_t_per_task(tiny_detector, data):
    s1 = ArrayWindowDataset(data.points[::2], data.robot_state[::2], data.task[::2])
    s2 = ArrayWindowDataset(data.points[1::2], data.robot_state[1::2], data.task[1::2])
    try:
        th = tiny_detector.calibrate(s1, s2, alpha=0.1, pooled=False)
        sc1 = tiny_detector.score(s1.get_batch(np.arange(len(s1))))
        sc2 = tiny_detector.score(s2.get_batch(np.arange(len(s2))))
        expected = task_thresholds(sc1, s1.task, sc2, s2.task, alpha=0.1)
        assert th.keys() == expected.keys() == {"task_right", "task_up"}
        for key in th:
            assert th[key] == pytest.approx(expected[key], rel=1e-9)
        assert tiny_detector.calibration["alpha"] == 0.1
        # about 10% of S2 windows of each task lie above their threshold
        above = np.mean([s > th[t] for s, t in zip(sc2, s2.task, strict=True)])
        assert above <= 0.1 + 1e-9
    finally:
        tiny_detector.thresholds, tiny_detector.calibration = {}, {}


def test_windows_score_much_higher_under_the_wrong_task(toy_windows):
    """Trained briefly on two toy tasks: task A's windows are anomalous under task B's condition."""
    ds = toy_windows(window=6, num_points=8, n_episodes=6)
    det = RCNFDetector(window=6, num_points=8, flow_steps=3, hidden=16, heads=2)
    det.fit(ds, epochs=8, batch_size=32, lr=3e-3, progress=False)
    held_out = toy_windows(window=6, num_points=8, n_episodes=2, seed=1)
    for own, other in (("task_right", "task_up"), ("task_up", "task_right")):
        idx = np.flatnonzero(np.asarray(held_out.task) == own)
        batch = held_out.get_batch(idx)
        s_own = det.score(batch)
        s_other = det.score({**batch, "task": [other] * len(idx)})
        assert np.all(s_other > s_own), f"{own}: some windows score lower under {other}"
        assert np.median(s_other - s_own) > 1.0, (own, np.median(s_other - s_own))
        # and held-out windows of their own task score like training windows
        train_own = det.score(ds.get_batch(np.flatnonzero(np.asarray(ds.task) == own)))
        assert abs(np.median(s_own) - np.median(train_own)) < 0.5


def test_without_task_embedding_the_task_does_not_matter(toy_windows):
    ds = toy_windows(window=6, num_points=8, n_episodes=2)
    det = RCNFDetector(window=6, num_points=8, flow_steps=1, hidden=8, task_embedding=False)
    det.fit(ds, epochs=1, batch_size=64, progress=False)
    batch = ds.get_batch(np.arange(6))
    np.testing.assert_array_equal(det.score(batch), det.score({**batch, "task": ["task_up"] * 6}))


def test_windows_score_natively_here_and_every_backend_agrees(tiny_detector, data):
    import pickle

    from rcnf_gym.detectors.rcnf.detector import BACKENDS, onnxruntime_available
    from rcnf_gym.detectors.rcnf.native import NativeScorer
    from rcnf_gym.detectors.rcnf.session import SessionScorer
    from rcnf_gym.monitoring import NETWORK_SCORE_RTOL

    assert onnxruntime_available()  # the test extra installs it: every path is tested
    assert tiny_detector.active_backend == "native"
    assert isinstance(tiny_detector.scorer(1), NativeScorer)
    through_onnxruntime = tiny_detector.with_backend("onnxruntime")
    assert isinstance(through_onnxruntime.scorer(1), SessionScorer)
    batch = _batch(data, range(6))
    reference = tiny_detector.score(batch)
    for backend in BACKENDS:
        other = tiny_detector.with_backend(backend)
        np.testing.assert_allclose(other.score(batch), reference, rtol=NETWORK_SCORE_RTOL)
    assert RCNFDetector(backend="torchscript").active_backend == "torchscript"
    assert RCNFDetector(jit=False).active_backend == "eager"
    with pytest.raises(ValueError, match="backend='tensorrt'"):
        RCNFDetector(backend="tensorrt")
    copied = pickle.loads(pickle.dumps(through_onnxruntime))  # the session is not pickled, but rebuilt
    np.testing.assert_array_equal(copied.score(batch), through_onnxruntime.score(batch))
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(tiny_detector)).score(batch), reference)

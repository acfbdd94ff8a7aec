"""``export_onnx`` and ``ONNXDetector``: an exported RC-NF (every ablation) or FailDetect detector scores
real LIBERO windows as the PyTorch detector does, carries its tasks, thresholds and band, and a file
that is not such an export is refused with a clear error."""

from __future__ import annotations

import json

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper

from rcnf_gym.data.windows import ArrayWindowDataset
from rcnf_gym.detectors import CheckpointError, load
from rcnf_gym.detectors.base import from_bytes
from rcnf_gym.detectors.export import export_bytes, export_onnx, exportable, uses_fused_ops
from rcnf_gym.detectors.faildetect.detector import FailDetectDetector
from rcnf_gym.detectors.onnx_detector import METADATA_KEY, ONNXBandDetector, ONNXDetector
from rcnf_gym.detectors.rcnf.config import ABLATIONS, RCNFConfig
from rcnf_gym.detectors.rcnf.detector import RCNFDetector
from rcnf_gym.errors import BadValueError
from rcnf_gym.monitoring import NETWORK_SCORE_RTOL, threshold_at

BOOK = "STUDY_SCENE1_pick_up_the_book_and_place_it_in_the_back_compartment_of_the_caddy"


@pytest.fixture(scope="module")
def real_windows(book_env):
    """Windows of T=12 from 70 steps of the book expert in the real LIBERO scene (two episodes)."""
    from rcnf_gym.experts import make_expert

    episodes = []
    for seed in (0, 1):
        obs, info = book_env.reset(seed=seed, options={"init_state_id": seed})
        expert = make_expert(BOOK, seed=seed)
        points, states = [], []
        for _ in range(70):
            points.append(obs["points"])
            states.append(obs["robot_state"])
            obs, _, _, _, info = book_env.step(expert(obs, info))
        episodes.append(
            {"points": np.array(points), "robot_state": np.array(states), "task": BOOK, "episode": seed}
        )
    return ArrayWindowDataset.from_episodes(episodes, window=12, pad_start=True)


def _all(dataset):
    return dataset.get_batch(np.arange(len(dataset)))


def _close(a, b):
    np.testing.assert_allclose(a, b, rtol=NETWORK_SCORE_RTOL, atol=1e-5 * np.abs(b).max())


@pytest.mark.parametrize("ablation", list(ABLATIONS))
def test_an_exported_rcnf_scores_real_windows_like_the_pytorch_detector(ablation, real_windows, tmp_path):
    det = RCNFDetector(RCNFConfig.ablation(ablation, flow_steps=2, num_points=real_windows.points.shape[2]))
    det.fit(real_windows, epochs=1, batch_size=64, progress=False)
    det.thresholds = {BOOK: 1.5}
    path = export_onnx(det, tmp_path / "rcnf.onnx", portable=ablation == "no_shape_branch")
    exported = load(path)
    assert isinstance(exported, ONNXDetector) and exported.kind == "rcnf"
    assert uses_fused_ops(path.read_bytes()) == (ablation != "no_shape_branch")
    batch = _all(real_windows)
    _close(exported.score(batch), det.score(batch))  # eager PyTorch, all windows in one batch
    one = {k: v[:1] for k, v in batch.items()}
    _close(exported.score(one), det.score(one))
    assert exported.window == 12 and exported.tasks == [BOOK] and exported.threshold(BOOK) == 1.5


def test_an_exported_faildetect_keeps_its_scores_and_its_band(make_toy_episodes, tmp_path):
    eps = make_toy_episodes({"task_right": 0.0, "task_up": 1.5}, 6, 20, 8, seed=0)
    train = ArrayWindowDataset.from_episodes(eps[:8], window=6, pad_start=True)
    s1 = ArrayWindowDataset.from_episodes(eps[8:10], window=6, pad_start=True)
    s2 = ArrayWindowDataset.from_episodes(eps[10:], window=6, pad_start=True)
    det = FailDetectDetector(window=6, num_points=8, down_dims=(8, 16), step_embed_dim=8, task_dim=4)
    with pytest.warns(UserWarning, match="calibration values"):  # two episodes a task
        det.fit(train, epochs=1, progress=False).calibrate(s1, s2)
    exported = from_bytes(export_bytes(det))
    assert isinstance(exported, ONNXBandDetector)
    _close(exported.score(_all(s2)), det.score(_all(s2)))
    for t in (0, 7, 19):
        assert threshold_at(exported, "task_up", t) == pytest.approx(threshold_at(det, "task_up", t))
    exported.save(tmp_path / "fd.onnx")
    assert load(tmp_path / "fd.onnx").band("task_up").to_dict() == det.band("task_up").to_dict()
    with pytest.warns(UserWarning, match="calibration values"):  # its own band, as FailDetect fits it
        exported.calibrate(s1, s2)
    for task in ("task_up", "task_right"):
        np.testing.assert_allclose(exported.band(task).upper, det.band(task).upper, rtol=1e-4)


def test_an_exported_detector_recalibrates_and_saves_its_thresholds(tiny_detector, tiny_data, tmp_path):
    exported = from_bytes(export_bytes(tiny_detector))
    exported.calibrate(tiny_data, tiny_data, level="window")
    exported.save(tmp_path / "again.onnx")
    again = load(tmp_path / "again.onnx")
    assert again.thresholds == exported.thresholds and again.calibration["level"] == "window"
    with pytest.raises(TypeError, match="scores only"):
        exported.fit(tiny_data)
    with pytest.raises(BadValueError, match=r"\.onnx"):
        exported.save(tmp_path / "model.pt")


def test_only_networks_export(tiny_data):
    from rcnf_gym.detectors.baselines import KNNDetector

    knn = KNNDetector(k=2).fit(tiny_data)
    assert exportable(RCNFDetector()) and not exportable(knn)
    with pytest.raises(TypeError, match="no ONNX export"):
        export_bytes(knn)


def _plain_model(opset: int = 20, metadata: str | None = None) -> bytes:
    node = helper.make_node("Identity", ["points"], ["score"])
    graph = helper.make_graph(
        [node],
        "g",
        [helper.make_tensor_value_info("points", TensorProto.FLOAT, [1])],
        [helper.make_tensor_value_info("score", TensorProto.FLOAT, [1])],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)])
    if metadata is not None:
        entry = model.metadata_props.add()
        entry.key, entry.value = METADATA_KEY, metadata
    return model.SerializeToString()


def _with_meta(data: bytes, **changes) -> bytes:
    model = onnx.load_from_string(data)
    for prop in model.metadata_props:
        if prop.key == METADATA_KEY:
            meta = json.loads(prop.value)
            meta.update(changes)
            prop.value = json.dumps(meta)
    return model.SerializeToString()


def test_files_that_are_not_a_readable_export_are_refused_clearly(tiny_detector, tmp_path):
    good = export_bytes(tiny_detector)
    cases = {
        "not_ours.onnx": (_plain_model(), "not an rcnf-gym detector export"),
        "garbage.onnx": (b"\x08\x07 not a model", "not a readable ONNX file"),
        "truncated.onnx": (good[: len(good) // 3], "not a readable ONNX file"),
        "newer.onnx": (_with_meta(good, format_version=99), "format_version 99"),
        "lacking.onnx": (_plain_model(metadata=json.dumps({"kind": "rcnf"})), "lacks"),
        "broken_json.onnx": (_plain_model(metadata="{kind"), "not valid JSON"),
    }
    for name, (data, message) in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(CheckpointError, match=message):
            load(tmp_path / name)
    model = onnx.load_from_string(good)
    model.opset_import[0].version = 99
    (tmp_path / "opset.onnx").write_bytes(model.SerializeToString())
    with pytest.raises(CheckpointError, match="opset 99"):
        load(tmp_path / "opset.onnx")
    with pytest.raises(FileNotFoundError, match="no exported detector"):
        load(tmp_path / "missing.onnx")


def test_without_onnxruntime_scoring_an_export_says_what_to_install(tiny_detector, monkeypatch):
    import sys

    from rcnf_gym._optional import MissingExtraError

    data = export_bytes(tiny_detector)
    monkeypatch.setitem(sys.modules, "onnxruntime", None)
    with pytest.raises(MissingExtraError, match=r"rcnf-gym\[deploy\]"):
        from_bytes(data)

"""Checkpoint files: dispatch on kind, clear errors for wrong, newer, damaged or missing files."""

from __future__ import annotations

import os
import subprocess
import sys
import types

import numpy as np
import pytest
import torch

import rcnf_gym.detectors as detectors
from rcnf_gym.detectors import CheckpointError, Detector, load
from rcnf_gym.detectors.base import FORMAT_VERSION, atomic_torch_save


class ConstantDetector(Detector):
    """A detector of another kind: scores every window with one number."""

    kind = "constant"

    def __init__(self, value: float = 1.0) -> None:
        super().__init__()
        self.value = value

    def fit(self, train, val=None, **kw):
        return self

    def score(self, batch):
        return np.full(len(batch["task"]), self.value)

    def checkpoint(self):
        return {"config": {"value": self.value}, "state_dict": {}}

    @classmethod
    def from_checkpoint(cls, ckpt):
        det = cls(ckpt["config"]["value"])
        det._restore_common(ckpt)
        return det


@pytest.fixture
def constant_kind(monkeypatch):
    module = types.ModuleType("fake_detectors")
    module.ConstantDetector = ConstantDetector
    monkeypatch.setitem(sys.modules, "fake_detectors", module)
    monkeypatch.setitem(detectors.base._REGISTRY, "constant", "fake_detectors:ConstantDetector")


def test_load_dispatches_on_kind(tmp_path, constant_kind, tiny_detector):
    det = ConstantDetector(2.5)
    det.thresholds = {"a": 3.0}
    det.save(tmp_path / "c.pt")
    back = load(tmp_path / "c.pt")
    assert isinstance(back, ConstantDetector) and back.value == 2.5 and back.threshold("a") == 3.0
    tiny_detector.save(tmp_path / "r.pt")
    assert type(load(tmp_path / "r.pt")).__name__ == "RCNFDetector"


def test_checkpoint_holds_the_common_keys(tmp_path, tiny_detector):
    ckpt = torch.load(tiny_detector.save(tmp_path / "m.pt"), weights_only=True)
    for key in (
        "kind",
        "format_version",
        "config",
        "state_dict",
        "vocabulary",
        "normalization",
        "thresholds",
    ):
        assert key in ckpt
    assert ckpt["kind"] == "rcnf" and ckpt["format_version"] == FORMAT_VERSION
    assert ckpt["package_version"] == __import__("rcnf_gym").__version__
    assert ckpt["vocabulary"]["prompts"]["task_up"] == "move the objects up"
    assert len(ckpt["normalization"]["robot_state_mean"]) == 16


def test_another_detectors_checkpoint_is_refused(tmp_path, constant_kind):
    from rcnf_gym.detectors.rcnf.detector import RCNFDetector

    ConstantDetector().save(tmp_path / "c.pt")
    with pytest.raises(CheckpointError, match="is a 'constant' checkpoint, not 'rcnf'"):
        RCNFDetector.load(tmp_path / "c.pt")


def test_unknown_kind_and_newer_version(tmp_path):
    torch.save({"kind": "mystery", "format_version": 1, "config": {}, "state_dict": {}}, tmp_path / "m.pt")
    with pytest.raises(CheckpointError, match="unknown detector kind 'mystery'; known kinds: .*'rcnf'"):
        load(tmp_path / "m.pt")
    newer = {"kind": "rcnf", "format_version": FORMAT_VERSION + 1, "config": {}, "state_dict": {}}
    torch.save({**newer, "package_version": "9.0"}, tmp_path / "n.pt")
    with pytest.raises(CheckpointError, match=r"format_version 2, newer.*rcnf-gym 9.0: upgrade"):
        load(tmp_path / "n.pt")


def test_damaged_missing_and_foreign_files(tmp_path, tiny_detector):
    path = tiny_detector.save(tmp_path / "m.pt")
    data = path.read_bytes()
    (tmp_path / "trunc.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="trunc.pt' is not a readable detector checkpoint"):
        load(tmp_path / "trunc.pt")
    (tmp_path / "junk.pt").write_bytes(os.urandom(2000))
    with pytest.raises(CheckpointError, match="corrupt or truncated"):
        load(tmp_path / "junk.pt")
    torch.save(torch.zeros(3), tmp_path / "tensor.pt")
    with pytest.raises(CheckpointError, match="is not a detector checkpoint: needs keys"):
        load(tmp_path / "tensor.pt")
    with pytest.raises(FileNotFoundError, match="no detector checkpoint at .*nothing.pt"):
        load(tmp_path / "nothing.pt")


def test_checkpoint_bytes_are_checked_like_files(tiny_detector):
    import io

    from rcnf_gym.detectors.base import from_bytes

    again = from_bytes(tiny_detector.to_bytes())
    assert type(again) is type(tiny_detector) and again.thresholds == tiny_detector.thresholds
    newer = {**tiny_detector.full_checkpoint(), "format_version": 999}
    buffer = io.BytesIO()
    torch.save(newer, buffer)
    with pytest.raises(CheckpointError, match="the checkpoint bytes has checkpoint format_version 999"):
        from_bytes(buffer.getvalue())
    with pytest.raises(CheckpointError, match="not a readable detector checkpoint"):
        from_bytes(b"junk")


def test_atomic_save_keeps_the_old_file_when_writing_fails(tmp_path, monkeypatch):
    target = atomic_torch_save({"v": 1}, tmp_path / "x.pt")

    def broken_save(obj, f):
        f.write(b"half a file")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", broken_save)
    with pytest.raises(OSError, match="disk full"):
        atomic_torch_save({"v": 2}, target)
    monkeypatch.undo()
    assert torch.load(target, weights_only=True) == {"v": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.pt"]


def test_threshold_needs_calibration():
    det = ConstantDetector()
    with pytest.raises(RuntimeError, match="call calibrate"):
        det.threshold("a")
    det.thresholds = {"a": 1.0}
    with pytest.raises(KeyError, match=r"no threshold for task 'b'; calibrated tasks: \['a'\]"):
        det.threshold("b")


def test_importing_the_package_does_not_import_torch():
    code = (
        "import sys, rcnf_gym, rcnf_gym.detectors, rcnf_gym.detectors.rcnf, rcnf_gym.cli, "
        "rcnf_gym.data.windows; assert 'torch' not in sys.modules, 'torch was imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)

"""The library side of the error contract: typed errors that read as one sentence naming the bad
value, output and device checks, and an empty batch to any detector's ``score()``."""

from __future__ import annotations

import numpy as np
import pytest

from rcnf_gym.errors import (
    BadValueError,
    DeviceError,
    OutputError,
    UserError,
    check_device,
    check_output,
)


def test_every_typed_error_is_a_user_error_and_its_builtin():
    import rcnf_gym.errors as errors

    typed = [
        v
        for v in vars(errors).values()
        if isinstance(v, type) and issubclass(v, UserError) and v is not UserError
    ]
    assert len(typed) >= 9
    for cls in typed:
        assert cls.__mro__[2] is not object, f"{cls.__name__} derives from no builtin exception"
    assert (
        str(errors.UnknownNameError("--kind", "nn", ["rcnf", "knn"]))
        == "--kind: unknown name 'nn'; expected one of: rcnf, knn"
    )


def test_check_output(tmp_path):
    assert check_output(tmp_path / "new" / "deeper" / "f.h5") == tmp_path / "new" / "deeper" / "f.h5"
    assert not (tmp_path / "new").exists()  # nothing is created
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputError, match="it is a folder; expected a file path"):
        check_output(tmp_path)
    with pytest.raises(OutputError, match="it is a file; expected a folder"):
        check_output(tmp_path / "f", directory=True)
    with pytest.raises(OutputError, match=r"f is a file, so nothing can be created under it"):
        check_output(tmp_path / "f" / "x" / "y.h5")
    with pytest.raises(OutputError, match="not writable"):
        check_output("/sys/rcnf-gym/out.h5")
    assert isinstance(OutputError("x", "y"), OSError)


def test_check_device():
    assert check_device("cpu") == "cpu"
    with pytest.raises(DeviceError, match="--device foo: not a torch device"):
        check_device("foo")
    with pytest.raises(DeviceError, match="--device tpu"):
        check_device("tpu")
    import torch

    if not torch.cuda.is_available():
        with pytest.raises(DeviceError, match="--device cuda:1: torch sees no CUDA device"):
            check_device("cuda:1")


def _fitted(kind, toy_windows):
    from rcnf_gym.detectors.baselines import KNNDetector, MahalanobisDetector

    train, calib = toy_windows(seed=0), toy_windows(seed=1)
    if kind == "rcnf":
        from rcnf_gym.detectors.rcnf.detector import RCNFDetector

        return RCNFDetector(window=6, num_points=8, flow_steps=1, hidden=8, heads=2).fit(
            train, epochs=1, batch_size=64, progress=False
        )
    if kind == "faildetect":
        from rcnf_gym.detectors.faildetect.config import FailDetectConfig
        from rcnf_gym.detectors.faildetect.detector import FailDetectDetector

        cfg = FailDetectConfig(window=6, num_points=8, down_dims=(8, 16), task_dim=2)
        return FailDetectDetector(cfg).fit(train, epochs=1, batch_size=64, progress=False)
    if kind == "knn":
        return KNNDetector(k=2).fit(train)
    maha = MahalanobisDetector().fit(train)
    if kind == "per_task":
        from rcnf_gym.detectors.per_task import PerTaskDetector

        return PerTaskDetector({"all": maha})
    if kind == "state_referenced":
        from rcnf_gym.detectors.state_reference import StateReferencedDetector

        det = StateReferencedDetector(maha, k=2)
        det.calibrate(calib, calib, alpha=0.2, level="window", pooled=False)
        return det
    return maha


@pytest.mark.parametrize("kind", ["rcnf", "faildetect", "mahalanobis", "knn", "per_task", "state_referenced"])
def test_an_empty_batch_to_score_is_a_clear_error(kind, toy_windows):
    import torch

    torch.set_num_threads(1)
    det = _fitted(kind, toy_windows)
    empty = {"points": np.zeros((0, 6, 8, 2)), "robot_state": np.zeros((0, 6, 16)), "task": []}
    with pytest.raises(BadValueError, match=r"window batch: got '0 windows .*expected at least one window"):
        det.score(empty)
    one = toy_windows(seed=2).get_batch([0])
    assert det.score(one).shape == (1,)  # one window is fine

"""How much one window's score depends on the batch it is scored in.

RC-NF scores every window with its inference form as C++ where that is built (a window's score
is then the same in any batch, bit for bit). Without it, batches under ``EAGER_BATCH`` windows go
through the inference form in ONNX Runtime or TorchScript (what a monitor scores: one window per
env) and larger ones, on a CPU, through the eager flow and its fused per-point kernel (evaluation,
calibration). Those agree to float32 rounding, not bit for bit: relative differences stay below
:data:`~rcnf_gym.monitoring.NETWORK_SCORE_RTOL` (1e-4), as FailDetect's float32 network does; the
NumPy baselines agree to 1e-12.
"""

from __future__ import annotations

import numpy as np
import pytest
from monitoring_contract import KINDS, toy_windows

from rcnf_gym.monitoring import NETWORK_SCORE_RTOL, SCORE_RTOL, score_rtol


@pytest.fixture(scope="module")
def windows():
    return toy_windows(1, 7, 300)  # 2 episodes of 40 frames: 80 windows


def test_rcnf_scores_agree_across_the_inference_and_eager_paths_to_the_stated_tolerance(detectors, windows):
    from rcnf_gym.detectors.rcnf.detector import EAGER_BATCH

    detector = detectors["rcnf"].with_backend("onnxruntime")  # as where native is not built
    n = EAGER_BATCH + 5  # one eager call (of the 80 windows)
    together = detector.score(windows.get_batch(np.arange(n)))
    one_by_one = np.array([detector.score(windows.get_batch([i]))[0] for i in range(n)])
    np.testing.assert_allclose(together, one_by_one, rtol=NETWORK_SCORE_RTOL, atol=0)
    relative = np.abs(together - one_by_one) / np.abs(one_by_one)
    assert relative.max() < NETWORK_SCORE_RTOL
    assert not np.array_equal(together, one_by_one)


def test_rcnf_scores_a_window_alike_in_any_batch_bit_for_bit_where_native_is_built(detectors, windows):
    detector = detectors["rcnf"]
    if detector.active_backend != "native":
        pytest.skip("the native scorer is not built here (no C++ compiler)")
    together = detector.score(windows.get_batch(np.arange(80)))
    one_by_one = np.array([detector.score(windows.get_batch([i]))[0] for i in range(80)])
    np.testing.assert_array_equal(together, one_by_one)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("batch", [2, 37, 80])
def test_every_detector_scores_a_window_alike_in_any_batch(kind, batch, detectors, windows):
    detector = detectors[kind]
    one_by_one = np.array([detector.score(windows.get_batch([i]))[0] for i in range(len(windows))])
    together = np.concatenate(
        [
            detector.score(windows.get_batch(np.arange(s, min(s + batch, len(windows)))))
            for s in range(0, len(windows), batch)
        ]
    )
    expected = NETWORK_SCORE_RTOL if detector.kind in ("rcnf", "faildetect") else 1e-12
    np.testing.assert_allclose(together, one_by_one, rtol=expected, atol=0)
    assert score_rtol(detector) == max(expected, SCORE_RTOL)

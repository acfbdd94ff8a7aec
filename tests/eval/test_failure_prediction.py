"""Failure prediction on a policy's own rollouts: the metrics, recalibration, the evaluate command."""

from __future__ import annotations

import json

import numpy as np
import pytest
from episode_files import fit_mahalanobis, write_benchmark, write_policy_rollouts

from rcnf_gym.cli import main
from rcnf_gym.errors import WrongFileKindError
from rcnf_gym.eval.failure_prediction import (
    RolloutScores,
    calibrate_on_rollouts,
    evaluate_failure_prediction,
    failure_summary,
    first_alarm,
    length_matched,
)


def rollout(name, success, scores, threshold=1.0, task="A"):
    return RolloutScores(name, task, success, np.asarray(scores, float), threshold)


def test_metrics_count_alarms_per_episode_after_the_warmup():
    episodes = [
        rollout("f1", False, [0, 0, 0, 0, 0, 2, 2, 0, 0, 0]),  # alarm at 5 of 10
        rollout("f2", False, [0.5] * 10),  # never
        rollout("s1", True, [5, 0, 0, 0, 0, 0]),  # above threshold only in the warm-up
        rollout("s2", True, [0, 0, 0, 3, 0, 0]),  # a false alarm
        rollout("other", False, [0, 0, 9, 0], task="B"),
    ]
    out = failure_summary(episodes, warmup=2)
    task_a = out["per_task"]["A"]
    assert (task_a["failures"], task_a["successes"]) == (2, 2)
    assert task_a["tpr"] == 0.5 and task_a["tnr"] == 0.5 and task_a["balanced_accuracy"] == 0.5
    assert task_a["detection_fraction"] == 0.5 and task_a["steps_before_end"] == 5
    # peaks after warm-up: failures 1.0 and -0.5, successes -1.0 and 2.0
    assert task_a["episode_auc"] == 0.5
    assert out["tpr"] == pytest.approx(2 / 3) and out["per_task"]["B"]["successes"] == 0
    assert np.isnan(out["per_task"]["B"]["tnr"])


def test_a_time_varying_threshold_is_compared_frame_by_frame():
    band = np.array([10.0, 10.0, 1.0, 1.0])
    assert first_alarm(np.array([5.0, 5.0, 0.5, 2.0]), band, warmup=0) == 3


def test_length_matching_cuts_failures_to_their_task_s_longest_success():
    band = np.arange(10.0) + 1.0  # a time-varying threshold is cut with its scores
    episodes = [
        rollout("late", False, [0, 0, 0, 0, 0, 0, 0, 0, 20, 20], threshold=band),  # alarms only at step 8
        rollout("early", False, [0, 5, 0, 0, 0, 0, 0, 0, 0, 0], threshold=band),
        rollout("short", True, [0, 0, 0, 0, 0, 0]),
        rollout("long", True, [0, 0, 0, 0, 0, 0, 0]),
        rollout("no success", False, [0] * 9 + [20], task="B"),  # no success of B to match: kept whole
    ]
    matched = length_matched(episodes)
    assert [e.length for e in matched] == [7, 7, 6, 7, 10]
    assert np.array_equal(matched[0].threshold, band[:7]) and matched[2] is episodes[2]
    full, cut = failure_summary(episodes, warmup=0), failure_summary(matched, warmup=0)
    assert full["per_task"]["A"]["tpr"] == 1.0 and cut["per_task"]["A"]["tpr"] == 0.5
    assert cut["per_task"]["B"]["tpr"] == 1.0


def test_recalibration_on_the_policy_rollouts_uses_their_successes_only(tmp_path):
    det_path = fit_mahalanobis(tmp_path / "det")
    calib = write_policy_rollouts(tmp_path / "calib.h5", split="calib", n=12)
    from rcnf_gym.detectors import load

    det = load(det_path)
    threshold = calibrate_on_rollouts(det, calib)["TASK_A"]
    from rcnf_gym.eval.failure_prediction import score_rollouts

    scored = score_rollouts(det, calib)
    # with so few values the quantile is the largest deviation: had a failure's jumped points
    # been among them, the threshold would sit above that failure's peak
    assert threshold < min(float(e.scores.max()) for e in scored if not e.success)
    assert threshold >= max(float(e.scores[11:].max()) for e in scored if e.success) - 1e-9
    with pytest.raises(WrongFileKindError, match="no successful calib1 or calib2 rollouts"):
        calibrate_on_rollouts(load(det_path), write_policy_rollouts(tmp_path / "t2.h5", split="test"))


def test_a_task_needs_a_successful_calibration_rollout_in_either_split_unless_they_are_kept_apart(tmp_path):
    from rcnf_gym.detectors import load
    from rcnf_gym.detectors.faildetect.detector import FailDetectDetector

    det_path = fit_mahalanobis(tmp_path / "det")
    only_calib2 = write_policy_rollouts(tmp_path / "calib.h5", split="calib", n=12, failed_split="calib1")
    pooled = load(det_path)
    assert not pooled.calibration_splits_apart and FailDetectDetector.calibration_splits_apart
    assert calibrate_on_rollouts(pooled, only_calib2)["TASK_A"] > 0  # calib2's successes suffice
    apart = load(det_path)
    apart.calibration_splits_apart = True  # as FailDetect's band: centre from calib1, width from calib2
    with pytest.raises(WrongFileKindError, match=r"no successful calib1 rollouts of tasks \['TASK_A'\]"):
        calibrate_on_rollouts(apart, only_calib2)
    none = write_policy_rollouts(tmp_path / "none.h5", split="calib", n=2, failed_split="calib1")
    with pytest.raises(WrongFileKindError, match="no successful calib1 or calib2 rollouts"):
        calibrate_on_rollouts(load(det_path), none)


def test_a_detector_that_cannot_be_recalibrated_keeps_its_own_row(tmp_path, monkeypatch):
    import rcnf_gym.eval.failure_prediction as fp

    det = fit_mahalanobis(tmp_path / "maha")
    test = write_policy_rollouts(tmp_path / "test.h5", n=8)
    calib = write_policy_rollouts(tmp_path / "calib.h5", split="calib", n=12, failed_split="calib1")
    original = fp.calibrate_on_rollouts

    def kept_apart(detector, path, alpha=0.05, level="episode"):
        detector.calibration_splits_apart = True
        return original(detector, path, alpha, level)

    monkeypatch.setattr(fp, "calibrate_on_rollouts", kept_apart)
    with pytest.warns(UserWarning, match="maha: no policy-calibrated row"):
        results = evaluate_failure_prediction(
            [det.parent], test, tmp_path / "e", calibration=calib, progress=False
        )
    assert set(results) == {"maha"}
    assert "maha: no policy-calibrated row" in (tmp_path / "e" / "results.md").read_text()


def test_evaluate_writes_a_row_per_detector_and_calibration(tmp_path, capsys):
    det = fit_mahalanobis(tmp_path / "maha")
    test = write_policy_rollouts(tmp_path / "test.h5", n=8)
    calib = write_policy_rollouts(tmp_path / "calib.h5", split="calib", n=12, failures=False)
    out = tmp_path / "eval"
    assert (
        main(
            [
                "evaluate",
                "--benchmark",
                str(test),
                "--detectors",
                str(det.parent),
                "--calibration",
                str(calib),
                "--length-matched",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    results = json.loads((out / "results.json").read_text())
    assert set(results) == {
        "maha",
        "maha (policy-calibrated)",
        "maha, length-matched",
        "maha (policy-calibrated), length-matched",
    }
    assert (out / "scores_maha_policy-calibrated_length-matched.png").is_file()
    assert "length-matched rows" in (out / "results.md").read_text()
    own, recal = results["maha"], results["maha (policy-calibrated)"]
    assert own["tpr"] == 0.0 and own["tnr"] == 1.0  # the stand-in's own thresholds are 1e9
    assert recal["tpr"] == 1.0 and recal["failures"] == 4 and recal["successes"] == 4
    assert recal["episode_auc"] == 1.0 and 0.4 < recal["detection_fraction"] < 0.6
    assert (out / "scores_maha_policy-calibrated.png").stat().st_size > 1000
    assert "| maha (policy-calibrated) | 4 | 4 | 1.00 |" in capsys.readouterr().out


def test_calibration_flags_need_a_policy_benchmark(tmp_path):
    det = fit_mahalanobis(tmp_path / "maha")
    bench = write_benchmark(tmp_path / "bench.h5")
    test = write_policy_rollouts(tmp_path / "test.h5")
    args = ["evaluate", "--detectors", str(det.parent), "--out", str(tmp_path / "e"), "--no-progress"]
    with pytest.raises(ValueError, match="--calibration applies with a policy-rollout --benchmark only"):
        main([*args, "--benchmark", str(bench), "--calibration", str(test)])
    with pytest.raises(ValueError, match="--length-matched applies with a policy-rollout --benchmark only"):
        main([*args, "--benchmark", str(bench), "--length-matched"])
    with pytest.raises(WrongFileKindError, match="rollouts of the 'calib' ones"):
        evaluate_failure_prediction([det.parent], test, tmp_path / "e2", calibration=test, progress=False)
    with pytest.raises(WrongFileKindError, match="policy-rollout file for --benchmark"):
        evaluate_failure_prediction([det.parent], bench, tmp_path / "e3", progress=False)

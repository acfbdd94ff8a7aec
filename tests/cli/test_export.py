"""``rcnf-gym export``: a trained RC-NF written to ONNX and checked against PyTorch, then evaluated
like any other detector; detectors without an export and other file names are refused (one line,
exit 2)."""

from __future__ import annotations

import json

from episode_files import fit_mahalanobis

from rcnf_gym.cli import main, run


def _rcnf_run(demos, out):
    from rcnf_gym.detectors.rcnf.detector import RCNFDetector
    from rcnf_gym.detectors.training import open_splits

    splits = open_splits(demos, 12, stride=2)
    det = RCNFDetector(window=12, num_points=64, flow_steps=1, hidden=8, heads=2)
    det.fit(splits["train"], epochs=1, progress=False)
    det.calibrate(splits["calib1"], splits["calib2"])
    det.save(out / "model.pt")
    return out


def test_an_exported_rcnf_is_checked_and_evaluates_like_the_checkpoint(demos, bench, tmp_path, capsys):
    detector = _rcnf_run(demos, tmp_path / "rcnf")
    onnx_file = tmp_path / "deploy" / "rcnf.onnx"
    argv = ["export", "--detector", str(detector), "--out", str(onnx_file), "--check-data", str(demos)]
    assert main([*argv, "--windows", "16"]) == 0
    printed = capsys.readouterr().out
    assert f"wrote {onnx_file}" in printed and "checked on 16" in printed and "fused operators" in printed
    for source, out in ((detector, "eval_pt"), (onnx_file, "eval_onnx")):
        argv = [
            "evaluate",
            "--benchmark",
            str(bench),
            "--detectors",
            str(source),
            "--out",
            str(tmp_path / out),
        ]
        assert main([*argv, "--workers", "1", "--no-progress"]) == 0
    pt, onnx = (json.loads((tmp_path / d / "results.json").read_text()) for d in ("eval_pt", "eval_onnx"))
    for key in ("auc", "ap", "onset_auc", "tpr", "tnr"):  # the same verdicts from the same scores
        assert abs(onnx["rcnf"]["average"][key] - pt["rcnf"]["average"][key]) < 1e-6, key


def test_a_per_task_combination_exports_the_member_of_one_task(demos, tmp_path, capsys):
    from rcnf_gym.detectors import load
    from rcnf_gym.detectors.per_task import PerTaskDetector

    member = load(_rcnf_run(demos, tmp_path / "rcnf") / "model.pt")
    PerTaskDetector({"a": member}).save(tmp_path / "combined.pt")
    argv = ["export", "--detector", str(tmp_path / "combined.pt"), "--out", str(tmp_path / "a.onnx")]
    assert run(argv) == 2
    assert "--task: got None, expected one of the combination's tasks ['TASK_A']" in capsys.readouterr().err
    assert main([*argv, "--task", "TASK_A", "--windows", "4"]) == 0
    assert load(tmp_path / "a.onnx").tasks == ["TASK_A"]
    assert (
        run(
            ["export", "--detector", str(tmp_path / "rcnf"), "--out", str(tmp_path / "b.onnx"), "--task", "X"]
        )
        == 2
    )
    assert "--task applies with a per-task detector only" in capsys.readouterr().err


def test_what_cannot_be_exported_is_refused_in_one_line(demos, tmp_path, capsys):
    maha = fit_mahalanobis(tmp_path / "maha")
    assert run(["export", "--detector", str(maha), "--out", str(tmp_path / "m.onnx")]) == 2
    assert "an RC-NF or FailDetect detector (this one is 'mahalanobis')" in capsys.readouterr().err
    assert run(["export", "--detector", str(maha), "--out", str(tmp_path / "m.pt")]) == 2
    assert "ending in .onnx" in capsys.readouterr().err
    assert not (tmp_path / "m.onnx").exists()

"""``rcnf-gym diagnose``: the diagnosis page printed and written, the smoothing table on the
validation split and one chosen row on the test split, and its user errors (one line, exit 2)
found before any reading of scores."""

from __future__ import annotations

import json

import pytest
from episode_files import fit_mahalanobis, write_benchmark

from rcnf_gym.cli import main, run
from rcnf_gym.errors import BadValueError, ConflictingOptionsError, MissingFileError


def _evaluate(bench, detector, out):
    argv = ["evaluate", "--benchmark", str(bench), "--detectors", str(detector), "--out", str(out)]
    assert main([*argv, "--workers", "1", "--no-progress"]) == 0


def _diagnose(detector, eval_dir, bench, *extra):
    return [
        "diagnose",
        "--detector",
        str(detector),
        "--eval",
        str(eval_dir),
        "--benchmark",
        str(bench),
        *extra,
    ]


@pytest.fixture
def evaluated(bench, tmp_path):
    """A detector and a test-split benchmark it was evaluated on (in tmp_path/eval)."""
    fit_mahalanobis(tmp_path / "maha")
    _evaluate(bench, tmp_path / "maha", tmp_path / "eval")
    return tmp_path / "maha", tmp_path / "eval"


def test_the_diagnosis_is_printed_and_written(evaluated, bench, demos, capsys):
    detector, eval_dir = evaluated
    capsys.readouterr()
    assert main(_diagnose(detector, eval_dir, bench, "--data", str(demos), "--stride", "4")) == 0
    printed = capsys.readouterr().out
    out = eval_dir / "diagnose" / "maha"  # the default --out
    page = (out / "diagnosis.md").read_text()
    assert page in printed and f"diagnosis.md and diagnosis.json in {out}" in printed
    for section in ("## Demonstration splits", "## Per task", "## By expert phase", "## Without grasp+lift"):
        assert section in page
    diagnosis = json.loads((out / "diagnosis.json").read_text())
    assert set(diagnosis["splits"]) == {"train", "val", "calib1", "calib2"}
    assert diagnosis["tasks"][0]["anomalies"]["slippage"]["auc"] == pytest.approx(
        json.loads((eval_dir / "results.json").read_text())["maha"]["slippage"]["per_task"]["TASK_A"]["auc"]
    )


def test_smoothing_on_validation_starts_from_evaluates_row(tmp_path, capsys):
    val = write_benchmark(tmp_path / "val.h5", attrs={"benchmark_split": "val"})
    fit_mahalanobis(tmp_path / "maha")
    _evaluate(val, tmp_path / "maha", tmp_path / "val_eval")
    argv = _diagnose(tmp_path / "maha", tmp_path / "val_eval", val, "--smoothing", "1", "3", "margin")
    assert main([*argv, "--out", str(tmp_path / "d")]) == 0
    table = json.loads((tmp_path / "d" / "smoothing.json").read_text())
    assert [r["row"] for r in table] == ["score", "max k=1", "mean k=1", "max k=3", "mean k=3", "margin"]
    results = json.loads((tmp_path / "val_eval" / "results.json").read_text())["maha"]
    for row in table[:3]:  # k = 1 is the detector itself
        assert row["results"]["average"]["auc"] == pytest.approx(results["average"]["auc"])
        assert row["results"]["slippage"]["ap"] == pytest.approx(results["slippage"]["ap"])
    assert "| margin | " in capsys.readouterr().out


def test_a_test_split_benchmark_is_read_for_one_chosen_row(evaluated, bench, tmp_path, capsys):
    detector, eval_dir = evaluated
    out = tmp_path / "d"
    capsys.readouterr()
    assert run([*_diagnose(detector, eval_dir, bench, "--smoothing", "3"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "chosen on the validation benchmark" in err and not out.exists()
    with pytest.raises(ConflictingOptionsError, match="expected one max:K, mean:K or margin"):
        main([*_diagnose(detector, eval_dir, bench, "--smoothing", "max:3", "margin"), "--out", str(out)])
    assert main([*_diagnose(detector, eval_dir, bench, "--smoothing", "max:3"), "--out", str(out)]) == 0
    assert [r["row"] for r in json.loads((out / "smoothing.json").read_text())] == ["score", "max k=3"]


@pytest.mark.parametrize(
    "case, error, message",
    [
        (
            "no cache",
            MissingFileError,
            r"eval/scores: no such file; expected the scores of .* `rcnf-gym evaluate",
        ),
        (
            "no eval dir",
            MissingFileError,
            r"none: no such file; expected the output folder of `rcnf-gym evaluate",
        ),
        ("no benchmark", MissingFileError, r"missing.h5: no such file; expected a benchmark file"),
        (
            "--data with --smoothing",
            ConflictingOptionsError,
            r"--data applies to the diagnosis \(without --smoothing\) only",
        ),
        ("--stride without --data", ConflictingOptionsError, r"--stride applies with --data only"),
        ("bad setting", BadValueError, r"--smoothing: got 'max:0', expected K, max:K or mean:K"),
    ],
)
def test_user_errors_are_one_line(bench, demos, tmp_path, capsys, case, error, message):
    detector, eval_dir = tmp_path / "maha", tmp_path / "eval"
    fit_mahalanobis(detector)
    eval_dir.mkdir()  # evaluate's folder, without this detector's scores of the benchmark
    other = write_benchmark(tmp_path / "val.h5", attrs={"benchmark_split": "val"})
    argv = {
        "no cache": _diagnose(detector, eval_dir, bench),
        "no eval dir": _diagnose(detector, tmp_path / "none", bench),
        "no benchmark": _diagnose(detector, eval_dir, tmp_path / "missing.h5"),
        "--data with --smoothing": _diagnose(
            detector, tmp_path / "none", other, "--smoothing", "3", "--data", str(demos)
        ),
        "--stride without --data": _diagnose(detector, eval_dir, bench, "--stride", "4"),
        "bad setting": _diagnose(detector, eval_dir, other, "--smoothing", "max:0"),
    }[case]
    capsys.readouterr()
    assert run(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("rcnf-gym: error: ") and err.count("\n") == 1
    with pytest.raises(error, match=message):
        main(argv)


def test_docstring_examples():
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module("rcnf_gym.cli.diagnose"), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0

"""``reference``: one ``--k`` / ``--reach`` setting, or ``--grid``: every setting on a validation
benchmark from the base detector's cached scores, the best one kept; grid-only flags, several
values without ``--grid`` and a test-split file refused before any work."""

from __future__ import annotations

import json

import pytest
from episode_files import fit_mahalanobis, write_benchmark, write_demos

from rcnf_gym.cli import main, run
from rcnf_gym.detectors import load


@pytest.fixture
def files(tmp_path):
    demos = write_demos(tmp_path / "demos.h5")
    # a small jump: the settings' figures differ (with the default one, every AUC is 1)
    val = write_benchmark(tmp_path / "val.h5", attrs={"benchmark_split": "val"}, n=6, jump=0.1)
    fit_mahalanobis(tmp_path / "maha")
    return demos, val, tmp_path / "maha"


def _evaluate(bench, detector, out):
    argv = ["evaluate", "--benchmark", str(bench), "--detectors", str(detector), "--out", str(out)]
    return main([*argv, "--workers", "1", "--no-progress"])


def _reference(detector, demos, out, *flags):
    return ["reference", "--detector", str(detector), "--data", str(demos), "--out", str(out), *flags]


def test_plain_reference_takes_one_reach(files, tmp_path, capsys):
    demos, _, maha = files
    assert main(_reference(maha, demos, tmp_path / "ref", "--k", "2", "--reach", "none")) == 0
    det = load(tmp_path / "ref" / "model.pt")
    assert (det.k, det.reach) == (2, None)
    assert main(_reference(maha, demos, tmp_path / "ref2.pt", "--reach", "0.5")) == 0
    assert load(tmp_path / "ref2.pt").reach == 0.5
    with pytest.raises(SystemExit):
        main(_reference(maha, demos, tmp_path / "r", "--reach", "1.5"))
    assert "--reach: got 1.5, expected a quantile in (0, 1) or 'none'" in capsys.readouterr().err


def test_grid_writes_the_table_and_keeps_the_best_setting(files, tmp_path, capsys):
    demos, val, maha = files
    assert _evaluate(val, maha, tmp_path / "val_eval") == 0  # the base's scores, cached
    grid = ["--grid", "--k", "1", "3", "--reach", "none", "0.9", "--alpha", "0.2"]
    grid += ["--val-benchmark", str(val), "--val-eval", str(tmp_path / "val_eval")]
    capsys.readouterr()
    assert main(_reference(maha, demos, tmp_path / "ref", *grid)) == 0
    out = capsys.readouterr().out
    assert "| k=3 reach=None | 3 | None |" in out and "chose k=" in out
    record = json.loads((tmp_path / "ref" / "grid.json").read_text())
    rows = record["rows"]
    assert [(r["k"], r["reach"]) for r in rows] == [(None, None), (1, None), (1, 0.9), (3, None), (3, 0.9)]
    assert len({r["figure"] for r in rows[1:]}) > 1  # a choice to make
    best = max(rows[1:], key=lambda r: r["figure"])
    assert record["chosen"] == {"k": best["k"], "reach": best["reach"], "figure": best["figure"]}
    table = (tmp_path / "ref" / "grid.md").read_text()
    assert table.count("\n| ") == 6 and "(chosen)" in table and "val.h5" in table
    det = load(tmp_path / "ref" / "model.pt")
    assert (det.k, det.reach) == (best["k"], best["reach"])
    assert det.calibration["selected_on"]["benchmark"] == str(val)
    # the chosen row is what evaluating the saved detector on the validation benchmark gives
    assert _evaluate(val, tmp_path / "ref", tmp_path / "check") == 0
    direct = json.loads((tmp_path / "check" / "results.json").read_text())["ref"]["average"]
    chosen = next(r for r in rows[1:] if (r["k"], r["reach"]) == (best["k"], best["reach"]))["results"]
    for key in ("auc", "ap", "tpr", "tnr"):
        assert direct[key] == pytest.approx(chosen["average"][key], abs=1e-9), key
    # every --k is bounded by the reference windows, before the calibration windows are scored
    capsys.readouterr()
    assert run(_reference(maha, demos, tmp_path / "ref2", *grid, "--k", "1", "100000")) == 2
    assert "--k: got 100000, expected at most 150, the fewest reference windows" in capsys.readouterr().err


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--val-benchmark", "v.h5"], "--val-benchmark applies with --grid only"),
        (["--k", "1", "5"], "--k 1 5: several values apply with --grid only"),
        (["--reach", "none", "0.5"], "--reach none 0.5: several values apply with --grid only"),
        (["--grid", "--val-benchmark", "{val}"], "--grid needs --val-eval"),
        (["--grid", "--val-benchmark", "{test}", "--val-eval", "e"], "a benchmark of the test split"),
        (["--grid", "--val-benchmark", "{demos}", "--val-eval", "e"], "a demonstrations file"),
    ],
)
def test_grid_flags_are_checked_before_any_work(flags, message, files, tmp_path, capsys):
    demos, val, maha = files
    test = write_benchmark(tmp_path / "test.h5")  # records no split: a test benchmark
    flags = [f.format(val=val, test=test, demos=demos) for f in flags]
    assert run(_reference(maha, demos, tmp_path / "ref", *flags)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "ref").exists()


def test_grid_needs_the_base_scores_and_a_run_folder(files, tmp_path, capsys):
    demos, val, maha = files
    grid = ["--grid", "--val-benchmark", str(val), "--val-eval", str(tmp_path / "none")]
    assert run(_reference(maha, demos, tmp_path / "ref", *grid)) == 2
    assert "no cached scores of" in capsys.readouterr().err  # with the evaluate command to run
    assert run(_reference(maha, demos, tmp_path / "ref.pt", *grid)) == 2
    assert "with --grid, a run folder" in capsys.readouterr().err

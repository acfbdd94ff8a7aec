"""``rcnf-gym evaluate``: one mode's flags refused in the other, detector names that would collide,
files with no anomalies, uncalibrated detectors, unwritable outputs and a damaged score cache, all
found before any scoring."""

from __future__ import annotations

import importlib

import pytest
from episode_files import fit_mahalanobis, write_benchmark, write_demos

from rcnf_gym.cli import main, run
from rcnf_gym.errors import (
    ConflictingOptionsError,
    CorruptFileError,
    NotCalibratedError,
    OutputError,
    WrongFileKindError,
)

OFFLINE = importlib.import_module("rcnf_gym.eval.evaluate")  # the module (rcnf_gym.eval exports the function)


@pytest.fixture
def no_scoring(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("scoring started before the input was refused")

    monkeypatch.setattr(OFFLINE, "score_benchmark", refuse)


def _evaluate(bench, *detectors, out, extra=()):
    return [
        "evaluate",
        "--benchmark",
        str(bench),
        "--detectors",
        *map(str, detectors),
        "--out",
        str(out),
        "--workers",
        "1",
        "--no-progress",
        *extra,
    ]


def test_two_detectors_of_one_name_are_refused_with_a_hint(bench, tmp_path, capsys, no_scoring):
    fit_mahalanobis(tmp_path / "maha", seed=10)
    fit_mahalanobis(tmp_path / "other" / "maha", seed=20)
    assert run(_evaluate(bench, tmp_path / "maha", tmp_path / "other" / "maha", out=tmp_path / "e")) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "would both be named 'maha' in the tables" in err
    assert "rename one run folder, or pass a checkpoint file of its own name" in err
    with pytest.raises(ConflictingOptionsError, match="is given twice"):
        main(_evaluate(bench, tmp_path / "maha", tmp_path / "maha" / "model.pt", out=tmp_path / "e"))
    assert not (tmp_path / "e").exists()


def test_distinct_names_give_one_row_each(bench, tmp_path, capsys):
    import json

    fit_mahalanobis(tmp_path / "maha", seed=10)
    fit_mahalanobis(tmp_path / "maha_other.pt", seed=20)
    assert main(_evaluate(bench, tmp_path / "maha", tmp_path / "maha_other.pt", out=tmp_path / "e")) == 0
    results = json.loads((tmp_path / "e" / "results.json").read_text())
    names = results if isinstance(results, dict) else {r["name"] for r in results}
    assert {"maha", "maha_other"} <= set(names)


def test_a_file_with_no_anomalous_episode_is_refused(tmp_path, capsys, no_scoring):
    fit_mahalanobis(tmp_path / "maha")
    demos = write_demos(tmp_path / "demos.h5", splits={"train": 2})
    assert run(_evaluate(demos, tmp_path / "maha", out=tmp_path / "e")) == 2
    err = capsys.readouterr().err
    assert "demos.h5: a demonstrations file with no anomalous episode among its 2" in err
    normals = write_benchmark(tmp_path / "normals.h5", anomalous=False)
    with pytest.raises(WrongFileKindError, match="a benchmark file with no anomalous episode among its 4"):
        main(_evaluate(normals, tmp_path / "maha", out=tmp_path / "e"))


def test_an_uncalibrated_detector_is_refused_with_the_command_that_calibrates(bench, tmp_path, no_scoring):
    fit_mahalanobis(tmp_path / "raw", calibrated=False)
    with pytest.raises(
        NotCalibratedError,
        match=r"raw/model.pt: the detector has no thresholds.*rcnf-gym calibrate --detector",
    ):
        main(_evaluate(bench, tmp_path / "raw", out=tmp_path / "e"))


def test_an_output_that_is_a_file_is_refused_first(bench, tmp_path, no_scoring):
    fit_mahalanobis(tmp_path / "maha")
    (tmp_path / "results.json").write_text("{}")
    with pytest.raises(OutputError, match="it is a file; expected a folder"):
        main(_evaluate(bench, tmp_path / "maha", out=tmp_path / "results.json"))
    from rcnf_gym.eval.evaluate import evaluate  # the library checks it too, before scoring

    with pytest.raises(OutputError):
        evaluate(bench, [tmp_path / "maha"], tmp_path / "results.json", progress=False)


def test_a_truncated_score_cache_is_one_clear_line(bench, tmp_path, capsys):
    fit_mahalanobis(tmp_path / "maha")
    argv = _evaluate(bench, tmp_path / "maha", out=tmp_path / "e")
    assert main(argv) == 0
    (entry,) = (tmp_path / "e" / "scores").glob("maha-*.npz")
    entry.write_bytes(entry.read_bytes()[: entry.stat().st_size // 2])
    capsys.readouterr()
    assert run(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "a truncated or corrupt score cache entry" in err and "delete it" in err
    with pytest.raises(CorruptFileError):
        main(argv)
    entry.unlink()  # as the message says: then it scores again
    assert main(argv) == 0


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--live", "--benchmark", "b.h5"], "--benchmark applies without --live"),
        (["--live", "--chunk-size", "4"], "--chunk-size applies without --live"),
        (["--num-envs", "3"], "--num-envs applies with --live only"),
        (["--episodes", "5", "--max-steps", "100"], "--episodes, --max-steps apply with --live only"),
        (["--wrong-task"], "--wrong-task applies with --live only"),
        (["--ray-address", "auto"], "--ray-address applies with --backend ray only"),
    ],
)
def test_flags_of_the_other_mode_are_refused(flags, message, tmp_path, capsys):
    assert run(["evaluate", "--detectors", "runs/a", "--out", str(tmp_path / "e"), *flags]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err


def test_live_evaluation_checks_its_detectors_before_any_rollout(tmp_path, capsys):
    from rcnf_gym.eval.live import evaluate_live

    fit_mahalanobis(tmp_path / "maha", seed=10)
    fit_mahalanobis(tmp_path / "other" / "maha", seed=20)
    fit_mahalanobis(tmp_path / "raw", calibrated=False)

    def no_env(*args, **kwargs):
        raise AssertionError("an env was made before the detectors were checked")

    with pytest.raises(ConflictingOptionsError, match="would both be named 'maha'"):
        evaluate_live([tmp_path / "maha", tmp_path / "other" / "maha"], tmp_path / "e", env_factory=no_env)
    with pytest.raises(NotCalibratedError, match="raw/model.pt: the detector has no thresholds"):
        evaluate_live([tmp_path / "raw"], tmp_path / "e", env_factory=no_env)
    argv = ["evaluate", "--live", "--detectors", str(tmp_path / "maha"), str(tmp_path / "other" / "maha")]
    assert run([*argv, "--out", str(tmp_path / "e")]) == 2
    assert "would both be named 'maha'" in capsys.readouterr().err


def test_tasks_offline_scores_only_those_tasks_episodes(tmp_path, capsys):
    import json

    from rcnf_gym.envs.tasks import task_by_index

    kitchen, book = task_by_index(2).name, task_by_index(5).name
    bench = write_benchmark(tmp_path / "bench.h5", tasks=(kitchen, book))
    fit_mahalanobis(tmp_path / "maha", tasks=(book,))  # knows the book task only
    argv = _evaluate(bench, tmp_path / "maha", out=tmp_path / "e")
    assert main([*argv, "--tasks", "5"]) == 0
    assert "tasks 5 only**" in capsys.readouterr().out
    results = json.loads((tmp_path / "e" / "results.json").read_text())
    assert results["scored_tasks"] == [book] and list(results["maha"]["slippage"]["per_task"]) == [book]
    assert results["maha"]["slippage"]["episodes"] == 2  # of the book task's 4; the kitchen's 4 left out
    for tasks, message in [
        ("3", f"--tasks: got 3, expected a task with episodes in {bench}; task 3 (KITCHEN_SCENE4"),
        ("5,my_task", "--tasks: unknown name 'my_task'; expected one of: KITCHEN_SCENE3"),
    ]:
        assert run([*argv, "--tasks", tasks]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err and "STUDY_SCENE1" in err, err

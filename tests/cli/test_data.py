"""``collect``, ``build-benchmark``, ``stats`` and ``show-episode`` refuse bad input before any work
(no LIBERO scene is built here: every case fails before the first rollout)."""

from __future__ import annotations

import importlib

import h5py
import pytest
from episode_files import write_benchmark, write_demos

from rcnf_gym.cli import main, run
from rcnf_gym.data.episodes import check_append_compatible
from rcnf_gym.errors import ConflictingOptionsError, OutputError, WrongFileKindError

COLLECT = importlib.import_module("rcnf_gym.data.collect")  # the module (the package exports the function)


@pytest.fixture
def no_rollouts(monkeypatch):
    """Fail the test if a command gets as far as rolling out an episode."""

    def refuse(*args, **kwargs):
        raise AssertionError("the command started collecting before refusing its input")

    monkeypatch.setattr(COLLECT, "collect", refuse)


def test_collect_refuses_an_output_that_cannot_be_written(tmp_path, capsys, no_rollouts):
    (tmp_path / "a_file").write_text("")
    cases = {
        str(tmp_path): "it is a folder; expected a file path",  # --out DIR
        str(tmp_path / "a_file" / "demos.h5"): "is a file, so nothing can be created under it",
        "/sys/rcnf-gym-test/demos.h5": "is not writable",  # even root cannot write there
    }
    for out, message in cases.items():
        assert run(["collect", "--tasks", "5", "--episodes", "1", "--out", out]) == 2, out
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"--out {out}: cannot write output: " in err and message in err, err


@pytest.mark.parametrize("command", ["collect", "build-benchmark"])
def test_a_task_without_an_expert_is_refused_before_any_rollout(tmp_path, capsys, no_rollouts, command):
    out = str(tmp_path / "out.h5")
    assert run([command, "--tasks", "5,libero_goal:0", "--episodes", "1", "--out", out]) == 2
    err = capsys.readouterr().err
    assert "task without a scripted expert: got 300" in err and "import-demos" in err, err


def test_collect_will_not_append_other_points_or_to_a_benchmark(tmp_path, no_rollouts):
    demos = write_demos(tmp_path / "demos.h5", num_points=64, splits={"train": 1})
    with pytest.raises(WrongFileKindError, match="holds episodes of 64 points a frame, expected 32"):
        main(["collect", "--tasks", "5", "--num-points", "32", "--out", str(demos)])
    with pytest.raises(
        WrongFileKindError, match="holds points from 'geometry', expected points from 'segmentation'"
    ):
        main(["collect", "--tasks", "5", "--point-source", "segmentation", "--out", str(demos)])
    bench = write_benchmark(tmp_path / "bench.h5")
    with pytest.raises(
        WrongFileKindError, match="holds 'LIBERO-Anomaly-10' episodes, expected demonstrations"
    ):
        main(["collect", "--tasks", "5", "--out", str(bench)])
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    with pytest.raises(ValueError, match="not a readable HDF5 file"):
        main(["collect", "--tasks", "5", "--out", str(tmp_path / "junk.h5")])


def test_build_benchmark_will_not_append_to_demonstrations_or_another_split(tmp_path, no_rollouts):
    demos = write_demos(tmp_path / "demos.h5", splits={"train": 1})
    with pytest.raises(
        WrongFileKindError, match="holds demonstrations, expected 'LIBERO-Anomaly-10' episodes"
    ):
        main(["build-benchmark", "--tasks", "5", "--episodes", "1", "--out", str(demos)])
    bench = write_benchmark(tmp_path / "bench.h5", attrs={"benchmark_split": "val"})
    with pytest.raises(
        WrongFileKindError, match="holds the 'val' split's episodes, expected the 'test' split's"
    ):
        main(["build-benchmark", "--tasks", "5", "--episodes", "1", "--out", str(bench)])
    with pytest.raises(WrongFileKindError, match="64 points a frame, expected 16"):
        main(["build-benchmark", "--split", "val", "--tasks", "5", "--num-points", "16", "--out", str(bench)])


def test_check_append_compatible_passes_what_matches():
    import tempfile
    from pathlib import Path

    path = write_benchmark(Path(tempfile.mkdtemp()) / "b.h5", attrs={"benchmark_suite": "paper"})
    check_append_compatible(path, kind="LIBERO-Anomaly-10", split="test", suite="extended", num_points=64)
    check_append_compatible(path.with_name("new.h5"), kind="anything")  # nothing there yet
    with h5py.File(path, "a") as f:
        f.attrs["kind"] = "someone-elses-format"
    with pytest.raises(WrongFileKindError, match="an HDF5 file of kind 'someone-elses-format'"):
        check_append_compatible(path, kind="LIBERO-Anomaly-10")


def test_build_benchmark_refuses_flags_that_would_be_ignored(tmp_path, capsys, no_rollouts):
    out = str(tmp_path / "w.h5")
    cases = [
        (["--wrong-task", "--tasks", "2"], "--wrong-task runs on the book task (5) only; got --tasks '2'"),
        (["--wrong-task", "--suite", "extended"], "--suite applies without --wrong-task"),
        (["--suite", "extended", "--anomalies", "freeze"], "--anomalies replaces --suite"),
    ]
    for flags, message in cases:
        assert run(["build-benchmark", *flags, "--out", out]) == 2  # 2, not the 1 of SystemExit("...")
        assert message in capsys.readouterr().err
    with pytest.raises(ConflictingOptionsError):
        main(["build-benchmark", "--wrong-task", "--anomalies", "freeze", "--out", out])


def test_collect_split_and_its_deprecated_alias(tmp_path, capsys, monkeypatch):
    seen = {}

    def fake_collect(jobs, out, **kwargs):
        seen["splits"] = sorted({j.init_state_id for j in jobs})
        return {"jobs": len(jobs), "ran": 0, "kept": 0, "failures": []}

    monkeypatch.setattr(COLLECT, "collect", fake_collect)
    out = str(tmp_path / "d.h5")
    assert main(["collect", "--tasks", "5", "--episodes", "2", "--split", "calib1", "--out", out]) == 0
    calib1 = seen["splits"]
    assert "deprecated" not in capsys.readouterr().err
    assert main(["collect", "--tasks", "5", "--episodes", "2", "--splits", "calib1", "--out", out]) == 0
    assert seen["splits"] == calib1
    assert "rcnf-gym: warning: collect --splits is deprecated" in capsys.readouterr().err
    with pytest.raises(ValueError, match="--split: got 'calib3'"):
        main(["collect", "--tasks", "5", "--split", "calib3", "--out", out])


def test_stats_and_show_episode_check_their_outputs_first(tmp_path, capsys):
    bench = write_benchmark(tmp_path / "bench.h5")
    assert run(["stats", str(bench), "--md", str(tmp_path)]) == 2
    assert "--md " in capsys.readouterr().err
    assert run(["stats", str(bench), "--md", str(tmp_path / "s.md")]) == 0
    assert (tmp_path / "s.md").read_text().strip()
    with pytest.raises(OutputError, match="--out"):
        main(["show-episode", str(bench), "--out", str(tmp_path)])
    with pytest.raises(ConflictingOptionsError, match="--every applies with --frames or --gif only"):
        main(["show-episode", str(bench), "--every", "3"])

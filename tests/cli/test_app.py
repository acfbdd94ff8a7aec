"""The ``rcnf-gym`` console command: bad input is one clear line and exit status 2, not a traceback."""

import pytest

from rcnf_gym.cli import main, run


def test_bad_input_is_one_line_naming_the_bad_value(tmp_path, capsys):
    missing = tmp_path / "no-such-run"
    argv = ["evaluate", "--benchmark", str(tmp_path / "b.h5"), "--detectors", str(missing)]
    assert run(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("rcnf-gym: error: ") and str(missing) in err and "Traceback" not in err
    with pytest.raises(FileNotFoundError, match="no-such-run"):  # the Python entry point still raises
        main(argv)


def test_unknown_task_and_the_traceback_switch(tmp_path, capsys, monkeypatch):
    argv = ["collect", "--tasks", "no-such-task", "--episodes", "1", "--out", str(tmp_path / "d.h5")]
    assert run(argv) == 2
    assert "no-such-task" in capsys.readouterr().err
    monkeypatch.setenv("RCNF_GYM_TRACEBACK", "1")
    with pytest.raises((KeyError, ValueError)):
        run(argv)


def test_build_benchmark_names_an_anomaly_that_cannot_run(tmp_path, capsys):
    out = str(tmp_path / "b.h5")
    cases = {
        "fixture_change": "applies to none of the tasks [5]; it applies to task indices [2, 3, 8, 9]",
        "earthquake": "unknown anomaly 'earthquake'; expected a registered name (one of [",
        "no_such_module:Thing": "cannot import module 'no_such_module'",
        "rcnf_gym.anomalies.scene:SceneProbe": "not a subclass",
        "rcnf_gym.anomalies.base:NoAnomaly": "the anomaly of a normal episode",
    }
    for name, message in cases.items():
        argv = ["build-benchmark", "--tasks", "5", "--anomalies", name, "--episodes", "1", "--out", out]
        assert run(argv) == 2, name
        err = capsys.readouterr().err
        assert err.startswith("rcnf-gym: error: ") and message in err, (name, err)
    assert not (tmp_path / "b.h5").exists()

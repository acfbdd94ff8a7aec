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

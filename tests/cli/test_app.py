"""The ``rcnf-gym`` console command: bad input is one clear line and exit status 2, not a traceback;
Ctrl-C is one line and exit status 130; a bug keeps its traceback; the help explains the pipeline."""

import pytest

from rcnf_gym import cli
from rcnf_gym.cli import build_parser, main, run


def one_error_line(capsys) -> str:
    """The stderr of a run that failed on bad input: exactly one line, ``rcnf-gym: error: ...``."""
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("rcnf-gym: error: ") and "Traceback" not in err, err
    return lines[0]


def test_bad_input_is_one_line_naming_the_bad_value(tmp_path, capsys):
    missing = tmp_path / "no-such-run"
    argv = ["evaluate", "--benchmark", str(tmp_path / "b.h5"), "--detectors", str(missing)]
    assert run(argv) == 2
    assert str(missing) in one_error_line(capsys)
    with pytest.raises(FileNotFoundError, match="no-such-run"):  # the Python entry point still raises
        main(argv)


def test_unknown_task_and_the_traceback_switch(tmp_path, capsys, monkeypatch):
    argv = ["collect", "--tasks", "no-such-task", "--episodes", "1", "--out", str(tmp_path / "d.h5")]
    assert run(argv) == 2
    assert "no-such-task" in one_error_line(capsys)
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
        assert message in one_error_line(capsys), name
    assert not (tmp_path / "b.h5").exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["collect", "--workers", "0"], "--workers: got 0, expected an integer >= 1"),
        (["collect", "--workers", "-1"], "--workers: got -1, expected an integer >= 1"),
        (["build-benchmark", "--workers", "0"], "--workers: got 0"),
        (["evaluate", "--detectors", "a", "--workers", "0"], "--workers: got 0"),
        (["demo", "--workers", "-1"], "--workers: got -1"),
        (["demo", "--epochs", "0"], "--epochs: got 0, expected an integer >= 1"),
        (["rollout", "--steps", "-5"], "--steps: got -5, expected an integer >= 1"),
        (["show-episode", "f.h5", "--every", "-2"], "--every: got -2, expected an integer >= 1"),
        (["collect", "--tasks", ""], "--tasks: got '', expected at least one name or index"),
        (["train", "--data", "d.h5", "--kind", "nn"], "invalid choice: 'nn'"),
        (["train"], "the following arguments are required: --data"),
    ],
)
def test_usage_errors_are_one_line_with_status_2(argv, message, capsys):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    line = one_error_line(capsys)
    assert message in line and f"(see `rcnf-gym {argv[0]} --help`)" in line


def test_ctrl_c_is_one_line_and_status_130(monkeypatch, capsys):
    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr("rcnf_gym.cli.data.run_stats", interrupted)
    assert run(["stats", "any.h5"]) == 130
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("rcnf-gym: interrupted") and "go on" in err


def test_a_bug_keeps_its_traceback(monkeypatch):
    def bug(args):
        raise ZeroDivisionError("a bug, not bad input")

    monkeypatch.setattr("rcnf_gym.cli.data.run_stats", bug)
    with pytest.raises(ZeroDivisionError):
        run(["stats", "any.h5"])


def test_user_errors_cover_the_typed_errors_and_the_builtins_library_checks_raise():
    from rcnf_gym.errors import UserError

    assert cli.USER_ERRORS == (UserError, FileNotFoundError, ValueError, KeyError)


def test_the_help_lists_the_pipeline_in_order_on_one_screen():
    parser = build_parser()
    commands = list(parser._subparsers._group_actions[0].choices)
    pipeline = [
        "collect",
        "import-demos",
        "build-benchmark",
        "train",
        "calibrate",
        "reference",
        "combine",
        "evaluate",
        "diagnose",
        "demo",
    ]
    assert commands[: len(pipeline)] == pipeline
    assert commands[len(pipeline) :] == [
        "run",
        "export",
        "train-policy",
        "stats",
        "show-episode",
        "rollout",
        "train-baseline",
    ]
    text = parser.format_help()
    assert "collect -> build-benchmark -> train -> calibrate / reference / combine -> evaluate" in text
    assert len(text.splitlines()) <= 40, "rcnf-gym --help should fit one screen"


def test_every_long_command_takes_no_progress_and_one_workers_default():
    from rcnf_gym.cli.common import DEFAULT_WORKERS

    parser = build_parser()
    subs = parser._subparsers._group_actions[0].choices
    for name in ("collect", "import-demos", "build-benchmark", "train", "evaluate", "demo", "train-policy"):
        dests = {a.dest: a for a in subs[name]._actions}
        assert "no_progress" in dests, name
        if "workers" in dests:
            assert dests["workers"].default == DEFAULT_WORKERS, name
    assert {n for n in subs if "workers" in {a.dest for a in subs[n]._actions}} == {
        "collect",
        "build-benchmark",
        "evaluate",
        "demo",
        "train-policy",  # its validation rollouts
    }


def test_python_m_runs_the_command(tmp_path):
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "rcnf_gym.cli", "stats", str(tmp_path / "none.h5")],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and out.stderr.startswith("rcnf-gym: error: ") and "none.h5" in out.stderr

"""An experiment file is checked on load: unknown stages and keys, wrong types, missing keys,
settings a detector kind does not have, inputs that no step makes, cycles."""

from __future__ import annotations

import pytest

from rcnf_gym.cli import run
from rcnf_gym.errors import BadValueError, CorruptFileError, MissingFileError, UnknownNameError
from rcnf_gym.experiments.plan import build_plan
from rcnf_gym.experiments.schema import load_experiment, parse_experiment

HEAD = '[experiment]\nname = "x"\n'
KNN = '[train.knn]\nkind = "knn"\ndata = "demos.h5"\nout = "runs/knn"\n'
EVAL = '[evaluate.test]\nbenchmark = "bench.h5"\ndetectors = ["runs/knn"]\nout = "runs/eval"\n'


@pytest.mark.parametrize(
    "text, error, message",
    [
        (
            HEAD + KNN + "[trian.x]\n",
            UnknownNameError,
            "x.toml: stage: unknown name 'trian'; expected one of: experiment, defaults, data",
        ),
        (HEAD + KNN + "strid = 2\n", UnknownNameError, "x.toml [train.knn]: unknown name 'strid'"),
        (
            HEAD + KNN + 'stride = "2"\n',
            BadValueError,
            "x.toml [train.knn] stride: got '2', expected an integer",
        ),
        (
            HEAD + KNN + "stride = 0\n",
            BadValueError,
            "x.toml [train.knn] stride: got 0, expected an integer >= 1",
        ),
        (HEAD + KNN.replace('"knn"', '"knm"', 1), BadValueError, "kind: got 'knm', expected one of 'rcnf'"),
        (
            HEAD + KNN.replace('out = "runs/knn"\n', ""),
            BadValueError,
            "x.toml [train.knn] out: got None, expected a string",
        ),
        (HEAD + KNN + "settings = { hidden = 64 }\n", BadValueError, "hidden does not apply to kind 'knn'"),
        (HEAD + KNN + "alpha = 1.5\n", BadValueError, "alpha: got 1.5, expected a number in (0, 1)"),
        (HEAD + KNN + "[defaults.evaluat]\n", UnknownNameError, "[defaults]: stage: unknown name 'evaluat'"),
        (HEAD + '[combine.c]\nout = "runs/c"\n', BadValueError, "exactly one of the two keys"),
        (HEAD + EVAL.replace('["runs/knn"]', "[]"), BadValueError, "at least one detector"),
        (HEAD, BadValueError, "at least one [STAGE.NAME] table"),
        (HEAD.replace('"x"', '"x"\nthreads = 0') + KNN, BadValueError, "[experiment] threads: got 0"),
        ('[experiment]\nname = "x"\n[train.knn\n', CorruptFileError, "not valid TOML"),
    ],
)
def test_bad_files_are_refused_with_a_message_naming_the_place(text, error, message):
    with pytest.raises(error) as info:
        parse_experiment(text, "x.toml")
    assert message in str(info.value)


def test_a_path_that_no_step_makes_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "demos.h5").write_bytes(b"")
    exp = parse_experiment(HEAD + KNN + EVAL.replace("bench.h5", "nowhere.h5"), "x.toml")
    with pytest.raises(
        MissingFileError, match=r"nowhere.h5: no such file; .*\[evaluate.test\] reads it; no step writes it"
    ):
        build_plan(exp)
    exp = parse_experiment(HEAD + KNN + EVAL.replace('["runs/knn"]', '["runs/other"]'), "x.toml")
    (tmp_path / "bench.h5").write_bytes(b"")
    with pytest.raises(MissingFileError, match="runs/other/model.pt"):
        build_plan(exp)
    assert build_plan(parse_experiment(HEAD + KNN + EVAL, "x.toml")).order == ["train.knn", "evaluate.test"]


def test_steps_that_need_each_other_are_refused(tmp_path):
    text = HEAD + (
        '[combine.a]\ncandidates = ["runs/b"]\nout = "runs/a"\n'
        '[combine.b]\ncandidates = ["runs/a"]\nout = "runs/b"\n'
    )
    with pytest.raises(BadValueError, match="combine.a -> combine.b -> combine.a"):
        build_plan(parse_experiment(text, "x.toml"))


def test_uses_reads_another_file_and_refuses_a_cycle(tmp_path):
    (tmp_path / "base.toml").write_text('[experiment]\nname = "base"\n' + KNN)
    (tmp_path / "top.toml").write_text('[experiment]\nname = "top"\nuses = ["base.toml"]\n' + EVAL)
    (tmp_path / "bench.h5").write_bytes(b"")
    exp = load_experiment(tmp_path / "top.toml")
    assert [u.name for u in exp.uses] == ["base"]
    plan = build_plan(exp, check_inputs=False)
    assert plan.order == ["base:train.knn", "evaluate.test"]
    assert plan.steps[0].record.as_posix() == "runs/base/steps/train.knn.json"
    (tmp_path / "base.toml").write_text('[experiment]\nname = "base"\nuses = ["top.toml"]\n' + KNN)
    with pytest.raises(BadValueError, match="in a cycle"):
        load_experiment(tmp_path / "top.toml")


def test_the_command_reports_a_bad_file_in_one_line(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(HEAD + KNN + "strid = 2\n")
    assert run(["run", str(path), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rcnf-gym: error: ") and "unknown name 'strid'" in err and err.count("\n") == 1
    assert run(["run", str(tmp_path / "none.toml")]) == 2
    assert "none.toml: no such file" in capsys.readouterr().err

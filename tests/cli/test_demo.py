"""``rcnf-gym demo`` refuses bad input before collecting; the library never runs the CLI by argv."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import rcnf_gym.demo as demo
from rcnf_gym.cli import main, run
from rcnf_gym.errors import BadValueError

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def no_collecting(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("the demo started collecting before refusing its input")

    monkeypatch.setattr(demo, "collect", refuse)


def test_demo_refuses_bad_input_before_collecting(tmp_path, capsys, no_collecting):
    with pytest.raises(BadValueError, match="--epochs: got 0, expected an integer >= 1"):
        demo.run_demo(tmp_path / "d", epochs=0)
    with pytest.raises(BadValueError, match="--workers: got 0"):
        demo.run_demo(tmp_path / "d", workers=0)
    with pytest.raises(BadValueError, match="--suite: got 'big'"):
        demo.run_demo(tmp_path / "d", suite="big")
    (tmp_path / "file").write_text("")
    assert run(["demo", "--out", str(tmp_path / "file")]) == 2
    assert "it is a file; expected a folder" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["demo", "--epochs", "0"])


def test_the_demo_trains_through_the_library(tmp_path, monkeypatch):
    """The demo's steps in order, with collection and evaluation stood in for: training is a call of
    train_detector, not an argv list handed to the CLI."""
    import importlib

    training = importlib.import_module("rcnf_gym.detectors.training")
    calls = []
    monkeypatch.setattr(demo, "collect", lambda jobs, out, **kw: calls.append(("collect", Path(out).name)))
    monkeypatch.setattr(
        training,
        "train_detector",
        lambda kind, data, out, **kw: calls.append(("train", kind, kw["options"].epochs)),
    )
    evaluate = importlib.import_module("rcnf_gym.eval.evaluate")

    def fake_evaluate(bench, detectors, out_dir, **kw):
        calls.append(("evaluate", [Path(d).name for d in detectors]))
        Path(out_dir).mkdir(parents=True)
        (Path(out_dir) / "results.md").write_text("table")
        return {}

    monkeypatch.setattr(evaluate, "evaluate", fake_evaluate)
    demo.run_demo(tmp_path / "d", epochs=3, suite="extended", progress=False)
    assert calls == [
        ("collect", "demos.h5"),
        ("train", "rcnf", 3),
        ("train", "context", None),
        ("train", "mahalanobis", None),
        ("train", "knn", None),
        ("collect", "benchmark_extended.h5"),
        ("evaluate", ["rcnf", "context", "mahalanobis", "knn"]),
    ]


def test_no_library_code_calls_the_cli_by_argv():
    offenders = []
    for folder in ("rcnf_gym", "benchmarks", "examples", "scripts"):
        for path in (ROOT / folder).rglob("*.py"):
            if path.parent.name == "cli" and path.parent.parent.name == "rcnf_gym":
                continue  # the CLI itself
            text = path.read_text()
            if re.search(r"from rcnf_gym\.cli import[^\n]*\bmain\b|rcnf_gym\.cli\.main\(|cli\(\[", text):
                offenders.append(str(path.relative_to(ROOT)))
    assert offenders == []

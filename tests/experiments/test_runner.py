"""The runner's real stages on tiny episode files (no simulator): train, combine (with the choice
on a validation evaluation), calibrate, reference, evaluate and plots; then resume and reruns."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from episode_files import write_demos
from fake_episodes import fake_episode

from rcnf_gym.cli import main
from rcnf_gym.errors import ConflictingOptionsError
from rcnf_gym.experiments.runner import run_experiment

TASKS = ("TASK_A", "TASK_B")


def write_bench(path, split="test"):
    """Both tasks, normal and slippage-like episodes (points shifted from frame 15 on)."""
    from rcnf_gym.data.episodes import write_episode_file

    episodes = []
    for t, task in enumerate(TASKS):
        for k in range(4):
            ep = fake_episode(30, task=task, seed=100 + 10 * t + k, split=split, init_state_id=40 + k)
            if k % 2:
                ep["points"][15:] += 0.8 + 0.4 * t
                ep["anomaly_label"] = (np.arange(30) >= 15).astype(np.int8)
                ep["attrs"].update(anomaly_type="slippage", t_anomaly=15, anomaly_params={})
            episodes.append((f"{task}_{k}", ep))
    attrs = {
        "benchmark": "LIBERO-Anomaly-10",
        "benchmark_split": split,
        "num_points": 64,
        "point_source": "geometry",
    }
    write_episode_file(path, episodes, attrs)


EXPERIMENT = """
[experiment]
name = "tiny"
out = "runs/tiny"
uses = []

[defaults.train]
data = "demos.h5"
calibrate = true

[train.maha]
kind = "mahalanobis"
out = "runs/maha"
per_task = true

[train.knn]
kind = "knn"
out = "runs/knn"
per_task = true
settings = {{ k = {k} }}

[combine.mix]
candidates = ["runs/knn", "runs/maha"]
out = "runs/mix"

[evaluate.val]
benchmark = "val.h5"
detectors = ["runs/maha", "runs/mix"]
out = "runs/val_eval"
workers = 1

[combine.chosen]
candidates = ["runs/maha", "runs/mix"]
select_on = "runs/val_eval/results.json"
out = "runs/chosen"

[calibrate.maha_window]
detector = "runs/maha"
data = "demos.h5"
out = "runs/maha_window.pt"
level = "window"

[reference.chosen]
detector = "runs/chosen"
data = "demos.h5"
out = "runs/chosen_ref"
k = 2

[evaluate.test]
benchmark = "bench.h5"
detectors = ["runs/chosen", "runs/chosen_ref", "runs/maha_window.pt"]
out = "runs/eval"
workers = 1

[plots.auc]
results = "runs/eval/results.json"
detectors = ["chosen", "chosen_ref"]
anomalies = ["slippage"]
out = "runs/eval/auc.png"
"""


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_demos("demos.h5", tasks=TASKS)
    write_bench("bench.h5")
    write_bench("val.h5", split="val")
    (tmp_path / "tiny.toml").write_text(EXPERIMENT.format(k=3))
    return tmp_path


@pytest.mark.filterwarnings("ignore::UserWarning")  # few calibration values
def test_run_then_resume_then_rerun_what_changed(workdir, capsys):
    lines: list[str] = []
    ran = run_experiment("tiny.toml", progress=False, log=lines.append)
    assert ran == [
        "train.maha",
        "train.knn",
        "combine.mix",
        "evaluate.val",
        "combine.chosen",
        "calibrate.maha_window",
        "reference.chosen",
        "evaluate.test",
        "plots.auc",
    ]
    results = json.loads(Path("runs/eval/results.json").read_text())
    assert set(results) == {"chosen", "chosen_ref", "maha_window"}
    assert "val split" in Path("runs/val_eval/results.md").read_text()
    assert any(line.startswith("TASK_A") and "->" in line for line in lines)  # the choice, per task
    assert Path("runs/eval/auc.png").stat().st_size > 0
    assert "tables: runs/eval/results.md" in lines
    resolved = json.loads(Path("runs/tiny/experiment.resolved.json").read_text())
    assert resolved["train"]["knn"]["settings"] == {"window": 12, "k": 3, "max_reference": 5000}
    assert resolved["train"]["maha"]["stride"] == 1  # defaults filled in
    assert Path("runs/tiny/steps/evaluate.test.json").is_file()

    # a second run skips every step
    lines.clear()
    assert run_experiment("tiny.toml", progress=False, log=lines.append) == []
    assert sum(" done" in line for line in lines) == 9

    # an output changed by hand: its step makes it again, and the steps that read it run again
    os.utime("runs/chosen/model.pt", ns=(1, 1))
    again = ["combine.chosen", "reference.chosen", "evaluate.test", "plots.auc"]
    assert run_experiment("tiny.toml", progress=False, log=lines.append) == again

    # --stage: only that stage's steps
    Path("tiny.toml").write_text(
        EXPERIMENT.format(k=3).replace('level = "window"', 'level = "window"\nalpha = 0.1')
    )
    assert run_experiment("tiny.toml", stage="calibrate", progress=False, log=lines.append) == [
        "calibrate.maha_window"
    ]
    assert run_experiment("tiny.toml", progress=False, log=lines.append) == ["evaluate.test", "plots.auc"]


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_trained_run_with_other_settings_is_refused_and_stage_needs_what_is_done(workdir, capsys):
    with pytest.raises(
        ConflictingOptionsError, match="combine.mix needs train.knn, train.maha, which are not done"
    ):
        run_experiment("tiny.toml", stage="combine", progress=False, log=lambda s: None)
    run_experiment("tiny.toml", step="train.knn", progress=False, log=lambda s: None)
    Path("tiny.toml").write_text(EXPERIMENT.format(k=2))
    with pytest.raises(ConflictingOptionsError, match="trained with other settings"):
        run_experiment("tiny.toml", progress=False, log=lambda s: None)
    assert not Path("runs/maha").exists()  # refused before any work
    assert main(["run", "tiny.toml", "--dry-run"]) == 0
    assert "[2/9] train.knn  stale" in capsys.readouterr().out


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_combine_select_on_from_the_command_line(workdir, capsys):
    run_experiment("tiny.toml", stage="train", progress=False, log=lambda s: None)
    assert main(["combine", "--candidates", "runs/knn", "runs/maha", "--out", "runs/mix"]) == 0
    assert (
        main(
            [
                "evaluate",
                "--benchmark",
                "val.h5",
                "--detectors",
                "runs/maha",
                "runs/mix",
                "--out",
                "runs/v",
                "--workers",
                "1",
                "--no-progress",
            ]
        )
        == 0
    )
    capsys.readouterr()
    args = [
        "combine",
        "--candidates",
        "runs/maha",
        "runs/mix",
        "--select-on",
        "runs/v/results.json",
        "--out",
        "runs/c",
    ]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "2 tasks from 2 candidates" in out and ("-> maha" in out or "-> mix" in out)
    from rcnf_gym.detectors import load

    assert sorted(load("runs/c/model.pt").tasks) == list(TASKS)
    # choosing on test results is refused
    main(
        [
            "evaluate",
            "--benchmark",
            "bench.h5",
            "--detectors",
            "runs/maha",
            "runs/mix",
            "--out",
            "runs/t",
            "--workers",
            "1",
            "--no-progress",
        ]
    )
    with pytest.raises(ValueError, match="validation benchmark"):
        main([*args[:4], "--select-on", "runs/t/results.json", "--out", "runs/c2"])
    with pytest.raises(ConflictingOptionsError, match="--select-on applies with --candidates"):
        main(
            ["combine", "--detectors", "runs/maha", "--select-on", "runs/v/results.json", "--out", "runs/c3"]
        )


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_combine_takes_a_shared_member_whole_or_not_at_all(workdir):
    from rcnf_gym.detectors import load
    from rcnf_gym.detectors.per_task import PerTaskDetector
    from rcnf_gym.detectors.training import train_detector
    from rcnf_gym.errors import BadValueError
    from rcnf_gym.experiments.selection import combine_members

    train_detector("mahalanobis", "demos.h5", "runs/shared", log=lambda s: None)
    train_detector("mahalanobis", "demos.h5", "runs/pt", per_task=True, log=lambda s: None)
    det = combine_members(["runs/shared", "runs/pt"], "runs/c1", log=lambda s: None)
    assert sorted(det.tasks) == list(TASKS) and len(det.members) == 1  # the shared model, once
    PerTaskDetector({"TASK_A": load("runs/pt/tasks/TASK_A/model.pt")}).save("runs/only_a/model.pt")
    det = combine_members(["runs/only_a", "runs/pt"], "runs/c2", log=lambda s: None)
    assert len(det.members) == 2
    with pytest.raises(BadValueError, match="also judges"):
        combine_members(["runs/only_a", "runs/shared"], "runs/c3", log=lambda s: None)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_uses_runs_the_other_files_steps_that_make_the_inputs(workdir):
    Path("base.toml").write_text(
        '[experiment]\nname = "base"\n'
        '[train.knn]\nkind = "knn"\ndata = "demos.h5"\nout = "runs/knn"\n'
        '[train.unused]\nkind = "mahalanobis"\ndata = "demos.h5"\nout = "runs/unused"\n'
    )
    Path("top.toml").write_text(
        '[experiment]\nname = "top"\nuses = ["base.toml"]\n'
        '[evaluate.test]\nbenchmark = "bench.h5"\ndetectors = ["runs/knn"]\nout = "runs/eval"\nworkers = 1\n'
    )
    assert run_experiment("top.toml", progress=False, log=lambda s: None) == [
        "base:train.knn",
        "evaluate.test",
    ]
    assert not Path("runs/unused").exists()  # not needed by top.toml
    assert Path("runs/base/steps/train.knn.json").is_file()
    assert json.loads(Path("runs/base/experiment.resolved.json").read_text())["experiment"]["name"] == "base"
    assert json.loads(Path("runs/top/experiment.resolved.json").read_text())["experiment"]["uses"] == [
        "base.toml"
    ]


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_per_task_step_trains_in_lanes_then_joins_and_a_partial_run_is_not_done(workdir):
    from rcnf_gym.detectors import load

    Path("lanes.toml").write_text(
        '[experiment]\nname = "lanes"\n'
        '[train.pt]\nkind = "mahalanobis"\ndata = "demos.h5"\nout = "runs/pt"\nper_task = true\nlanes = 2\n'
    )
    assert run_experiment("lanes.toml", progress=False, log=lambda s: None) == ["train.pt"]
    assert sorted(load("runs/pt/model.pt").tasks) == list(TASKS)
    assert Path("runs/pt/lane1.log").is_file() and Path("runs/pt/lane2.log").is_file()
    lines: list[str] = []
    Path("runs/lanes/steps/train.pt.json").unlink()  # as if made outside this runner: its members decide
    for member in Path("runs/pt/tasks/TASK_B").iterdir():
        member.unlink()
    run_experiment("lanes.toml", dry_run=True, log=lines.append)
    assert "[1/1] train.pt  to run: 1 tasks are not trained yet" in lines[1]


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_reference_k_beyond_the_reference_windows_is_refused_as_on_the_command_line(workdir):
    from rcnf_gym.errors import BadValueError

    Path("tiny.toml").write_text(EXPERIMENT.format(k=3).replace("k = 2", "k = 100000"))
    with pytest.raises(
        BadValueError, match="--k: got 100000, expected at most .* reference windows of a task"
    ):
        run_experiment("tiny.toml", progress=False, log=lambda s: None)
    assert not Path("runs/chosen_ref").exists()

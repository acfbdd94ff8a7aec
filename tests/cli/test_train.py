"""``train`` (every kind), ``calibrate``, ``reference``, ``combine`` and the ``train-baseline``
alias, with a stand-in for rcnf_gym.data.demos where the data does not matter."""

from __future__ import annotations

import json
import re
import sys
import types

import numpy as np
import pytest

from rcnf_gym.cli import build_parser, main, run
from rcnf_gym.detectors import load
from rcnf_gym.errors import MissingFileError


@pytest.fixture
def parser():
    return build_parser()


@pytest.fixture
def demos(monkeypatch, toy_windows, tmp_path):
    """A fake demos module: open_window_splits returns toy splits and records its arguments."""
    calls = []

    def open_window_splits(path, window, stride, tasks=None, pad_start=False):
        calls.append((str(path), window, stride, tasks))
        return {
            "train": toy_windows(window=window, n_episodes=2, seed=0),
            "val": toy_windows(window=window, n_episodes=1, seed=1),
            "calib1": toy_windows(window=window, n_episodes=2, seed=2),
            "calib2": toy_windows(window=window, n_episodes=2, seed=3),
        }

    module = types.ModuleType("rcnf_gym.data.demos")
    module.open_window_splits = open_window_splits
    monkeypatch.setitem(sys.modules, "rcnf_gym.data.demos", module)
    path = tmp_path / "demos.h5"
    path.write_bytes(b"")
    return path, calls


def test_train_then_calibrate(parser, demos, tmp_path, capsys):
    data, calls = demos
    out = tmp_path / "run"
    args = parser.parse_args(
        ["train", "--data", str(data), "--out", str(out), "--window", "6", "--epochs", "2",
         "--hidden", "8", "--flow-steps", "1", "--batch-size", "32", "--no-progress"]
    )  # fmt: skip
    assert args.func(args) == 0
    assert calls == [(str(data), 6, 1, None)]
    det = load(out / "model.pt")
    assert det.config.window == 6 and len(det.history) == 2
    assert set(det.thresholds) == {"task_right", "task_up"} and det.calibration["alpha"] == 0.05
    assert "thresholds (alpha=0.05, per episode, both splits" in capsys.readouterr().out

    args = parser.parse_args(["calibrate", "--detector", str(out), "--data", str(data), "--alpha", "0.2",
                              "--out", str(tmp_path / "cal.pt"), "--stride", "2"])  # fmt: skip
    assert args.func(args) == 0
    assert calls[-1] == (str(data), 6, 2, ["task_right", "task_up"])  # window and tasks: the model's
    recal = load(tmp_path / "cal.pt")
    assert recal.calibration["alpha"] == 0.2
    for key in det.thresholds:
        assert recal.thresholds[key] <= det.thresholds[key]  # a lower quantile of the same scores

    args = parser.parse_args(["calibrate", "--detector", str(out / "model.pt"), "--data", str(data),
                              "--out", str(tmp_path / "split.pt"), "--split-calibration"])  # fmt: skip
    assert args.func(args) == 0
    assert "per episode, calib2" in capsys.readouterr().out
    split = load(tmp_path / "split.pt")
    assert (
        split.calibration["pooled"] is False
        and split.calibration["n_episodes"] < det.calibration["n_episodes"]
    )


def test_ablation_flag_and_missing_file(parser, demos, tmp_path):
    args = parser.parse_args(["train", "--data", str(tmp_path / "none.h5"), "--ablation", "no_robot_state"])
    assert args.ablation == "no_robot_state"
    with pytest.raises(MissingFileError, match="none.h5: no such file; expected a demonstrations file"):
        args.func(args)
    with pytest.raises(SystemExit):
        parser.parse_args(["train", "--data", "x.h5", "--ablation", "no_such_thing"])


@pytest.mark.filterwarnings("ignore:only .* calibration values")
def test_train_and_calibrate_on_a_real_episode_file(parser, tmp_path, make_toy_episodes):
    """End to end through rcnf_gym.data.demos: the HDF5 windows meet the detector's contract."""
    from rcnf_gym.data.episodes import write_episode_file

    splits = ["train", "train", "val", "calib1", "calib2"]
    episodes = []
    for k, split in enumerate(splits):
        for ep in make_toy_episodes({"TASK_R": 0.0, "TASK_U": np.pi / 2}, 1, 14, 8, seed=k):
            length = len(ep["points"])
            name = f"{ep['task']}_{k}"
            episodes.append((name, {
                "actions": np.zeros((length, 7), np.float32),
                "robot_state": ep["robot_state"].astype(np.float32),
                "points": ep["points"].astype(np.float32),
                "object_poses": np.zeros((length, 1, 7)),
                "object_names": ["cloud"],
                "phase": ["move"] * length,
                "is_success": np.ones(length, bool),
                "attrs": {"task_index": 0, "task_name": ep["task"], "prompt": f"move {ep['task']}",
                          "init_state_id": k, "seed": k, "split": split, "success": True, "reason": "",
                          "expert_params": {}},
            }))  # fmt: skip
    data = tmp_path / "demos.h5"
    write_episode_file(data, episodes, {"num_points": 8, "point_source": "geometry", "splits": {}})
    out = tmp_path / "run"
    args = parser.parse_args(["train", "--data", str(data), "--out", str(out), "--window", "6", "--epochs", "1",
                              "--hidden", "8", "--flow-steps", "1", "--no-progress"])  # fmt: skip
    assert args.func(args) == 0
    det = load(out / "model.pt")
    assert det.tasks == ["TASK_R", "TASK_U"] and det.resolve_task("move TASK_U") == "TASK_U"
    assert set(det.thresholds) == {"TASK_R", "TASK_U"}


def test_train_per_task_then_resume_and_calibrate(parser, monkeypatch, make_toy_episodes, tmp_path, capsys):
    from rcnf_gym.data.windows import ArrayWindowDataset
    from rcnf_gym.detectors.per_task import PerTaskDetector

    angles = {"task_right": 0.0, "task_up": np.pi / 2}
    calls = []

    def open_window_splits(
        path, window, stride, tasks=None, pad_start=False
    ):  # the toy tasks, filtered like the real one
        calls.append(tasks)
        keep = tasks or list(angles)
        return {
            split: ArrayWindowDataset.from_episodes(
                [e for e in make_toy_episodes(angles, n, 16, 8, seed) if e["task"] in keep], window=window
            )
            for split, n, seed in (("train", 2, 0), ("val", 1, 1), ("calib1", 2, 2), ("calib2", 2, 3))
        }

    module = types.ModuleType("rcnf_gym.data.demos")
    module.open_window_splits = open_window_splits
    monkeypatch.setitem(sys.modules, "rcnf_gym.data.demos", module)
    data, out = tmp_path / "demos.h5", tmp_path / "run"
    data.write_bytes(b"")
    argv = ["train", "--data", str(data), "--out", str(out), "--window", "6", "--epochs", "1", "--hidden", "8",
            "--flow-steps", "1", "--batch-size", "32", "--no-progress", "--per-task", "--resume"]  # fmt: skip
    args = parser.parse_args(argv)
    assert args.func(args) == 0
    assert calls == [None, ["task_right"], ["task_up"]]  # the file's tasks, then one task at a time
    det = load(out / "model.pt")
    assert isinstance(det, PerTaskDetector) and det.tasks == ["task_right", "task_up"]
    for task in det.tasks:
        member = load(out / "tasks" / task / "model.pt")
        assert member.tasks == [task] and det.threshold(task) == member.thresholds[task]
    assert "[task 2/2] task_up" in capsys.readouterr().out

    (out / "tasks" / "task_up" / "model.pt").unlink()  # as if stopped during the second task
    args = parser.parse_args(argv)
    assert args.func(args) == 0
    assert "task_right: trained already" in capsys.readouterr().out and calls[-1] == ["task_up"]

    args = parser.parse_args([*argv, "--hidden", "16"])  # a trained task of another width is not reused
    with pytest.raises(ValueError, match=r"task_right.*hidden=16 \(saved: 8\)"):
        args.func(args)

    args = parser.parse_args(["calibrate", "--detector", str(out), "--data", str(data), "--alpha", "0.3"])
    assert args.func(args) == 0
    assert calls[-1] == ["task_right", "task_up"] and load(out / "model.pt").calibration["alpha"] == 0.3


# ----------------------------------------------------------------------------- every kind, one command
def _no_training(monkeypatch):
    """Fail the test if a detector starts fitting."""
    import importlib

    training = importlib.import_module("rcnf_gym.detectors.training")

    def refuse(*args, **kwargs):
        raise AssertionError("training started before the input was refused")

    monkeypatch.setattr(training, "_train_one", refuse)


def test_every_rcnf_config_field_is_a_train_flag():
    from dataclasses import fields

    from rcnf_gym.detectors.faildetect.config import FailDetectConfig
    from rcnf_gym.detectors.rcnf.config import RCNFConfig

    parser = build_parser()
    train = parser._subparsers._group_actions[0].choices["train"]
    dests = {a.dest for a in train._actions}
    assert {f.name for f in fields(RCNFConfig)} <= dests
    assert {f.name for f in fields(FailDetectConfig)} <= dests
    args = parser.parse_args(
        ["train", "--data", "d.h5", "--heads", "4", "--no-shape-branch", "--radius", "3"]
    )
    assert (args.heads, args.shape_branch, args.radius, args.hidden) == (4, False, 3.0, None)


def test_the_optimisation_defaults_in_the_help_are_the_training_configs():
    from rcnf_gym.detectors.faildetect.train import FailDetectTrainConfig
    from rcnf_gym.detectors.rcnf.train import TrainConfig

    text = " ".join(build_parser()._subparsers._group_actions[0].choices["train"].format_help().split())
    rc, fd = TrainConfig(), FailDetectTrainConfig()
    said = re.search(
        r"rcnf: (\d+) epochs, batch (\d+), lr ([\de.-]+); faildetect: (\d+), (\d+), ([\de.-]+)\)", text
    )
    assert said, text
    assert [float(v) for v in said.groups()] == [
        rc.epochs,
        rc.batch_size,
        rc.lr,
        fd.epochs,
        fd.batch_size,
        fd.lr,
    ]


@pytest.mark.parametrize(
    "flags, message",
    [
        (
            ["--kind", "knn", "--hidden", "64"],
            "--hidden (--kind rcnf) applies to another kind, not --kind knn; leave it out",
        ),
        (
            ["--kind", "knn", "--epochs", "3"],
            "--epochs (--kind rcnf/faildetect) applies to another kind, not --kind knn",
        ),
        (
            ["--kind", "mahalanobis", "--k", "3"],
            "--k (--kind knn/context) applies to another kind, not --kind mahalanobis",
        ),
        (
            ["--kind", "faildetect", "--ablation", "no_robot_state"],
            "--ablation (--kind rcnf) applies to another kind",
        ),
        (
            ["--kind", "rcnf", "--down-dims", "8", "16"],
            "--down-dims (--kind faildetect) applies to another kind, not --kind rcnf",
        ),
        (["--kind", "knn", "--device", "cuda"], "--device (--kind rcnf/faildetect) applies to another kind"),
        (["--kind", "faildetect", "--resume"], "--resume continues RC-NF training"),
        (["--alpha", "2"], "--alpha: got 2.0, expected a number in (0, 1)"),
        (["--alpha", "0"], "--alpha: got 0.0, expected a number in (0, 1)"),
        (["--device", "foo"], "--device foo: not a torch device"),
        (["--hidden", "30", "--heads", "4"], "hidden (30) must be divisible by heads (4)"),
        (
            ["--no-shape-branch", "--no-positional-branch"],
            "at least one of shape_branch and positional_branch",
        ),
    ],
)
def test_train_refuses_before_any_work(flags, message, demos_file, monkeypatch, tmp_path, capsys):
    _no_training(monkeypatch)
    out = tmp_path / "run"
    assert run(["train", "--data", str(demos_file), "--out", str(out), *flags]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("rcnf-gym: error: ") and message in err, err
    assert not out.exists()


def test_train_without_cuda_says_so(demos_file, monkeypatch, tmp_path, capsys):
    torch = pytest.importorskip("torch")
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    _no_training(monkeypatch)
    assert run(["train", "--data", str(demos_file), "--out", str(tmp_path / "r"), "--device", "cuda"]) == 2
    assert "--device cuda: torch sees no CUDA device on this machine" in capsys.readouterr().err


def test_train_refuses_a_missing_file_a_benchmark_and_an_output_under_a_file(tmp_path, capsys):
    from episode_files import write_benchmark

    assert run(["train", "--kind", "knn", "--data", str(tmp_path / "missing.h5")]) == 2  # was exit 1
    assert "missing.h5: no such file; expected a demonstrations file" in capsys.readouterr().err
    bench = write_benchmark(tmp_path / "bench.h5")
    assert run(["train", "--kind", "knn", "--data", str(bench), "--out", str(tmp_path / "r")]) == 2
    assert "a LIBERO-Anomaly-10 benchmark file, expected a demonstrations file" in capsys.readouterr().err
    assert run(["train", "--kind", "knn", "--data", str(bench), "--out", str(bench / "run")]) == 2
    assert "cannot write output" in capsys.readouterr().err


def test_train_num_points_is_checked_against_the_data(demos_file, tmp_path):
    from rcnf_gym.errors import ConflictingOptionsError

    with pytest.raises(ConflictingOptionsError, match="--num-points 32: the demonstrations have 64"):
        main(["train", "--data", str(demos_file), "--out", str(tmp_path / "r"), "--num-points", "32"])


@pytest.fixture
def demos_file(tmp_path):
    from episode_files import write_demos

    return write_demos(tmp_path / "demos.h5")


@pytest.mark.parametrize("kind", ["mahalanobis", "knn"])
def test_train_kind_on_a_real_file_then_the_deprecated_alias(kind, demos_file, tmp_path, capsys):
    out = tmp_path / kind
    assert (
        main(["train", "--kind", kind, "--data", str(demos_file), "--out", str(out), "--alpha", "0.2"]) == 0
    )
    det = load(out / "model.pt")
    assert det.kind == kind and det.calibration["alpha"] == 0.2 and set(det.thresholds) == {"TASK_A"}
    assert "deprecated" not in capsys.readouterr().err
    old = tmp_path / f"{kind}_old"
    assert (
        main(
            ["train-baseline", "--kind", kind, "--data", str(demos_file), "--out", str(old), "--alpha", "0.2"]
        )
        == 0
    )
    assert "rcnf-gym: warning: `rcnf-gym train-baseline` is deprecated" in capsys.readouterr().err
    assert load(old / "model.pt").thresholds == det.thresholds  # the same detector


def test_calibrate_takes_a_run_folder_or_a_file_and_the_old_flag(demos_file, tmp_path, capsys):
    from episode_files import fit_mahalanobis

    ckpt = fit_mahalanobis(tmp_path / "maha", calibrated=False)
    assert main(["calibrate", "--detector", str(tmp_path / "maha"), "--data", str(demos_file)]) == 0
    assert load(ckpt).thresholds and "deprecated" not in capsys.readouterr().err
    assert main(["calibrate", "--model", str(ckpt), "--data", str(demos_file), "--alpha", "0.3"]) == 0
    assert "rcnf-gym: warning: --model is deprecated" in capsys.readouterr().err
    assert load(ckpt).calibration["alpha"] == 0.3
    with pytest.raises(ValueError, match="--detector: got None"):
        main(["calibrate", "--data", str(demos_file)])
    with pytest.raises(FileNotFoundError, match="nothing/model.pt: no such file"):
        main(["calibrate", "--detector", str(tmp_path / "nothing"), "--data", str(demos_file)])
    with pytest.raises(ValueError, match="--alpha: got 2.0"):
        main(["calibrate", "--detector", str(ckpt), "--data", str(demos_file), "--alpha", "2"])


def test_reference_refuses_more_neighbours_than_the_reference_has(demos_file, tmp_path, monkeypatch, capsys):
    from episode_files import fit_mahalanobis

    from rcnf_gym.detectors.state_reference import StateReferencedDetector

    fit_mahalanobis(tmp_path / "maha")

    def refuse(*args, **kwargs):
        raise AssertionError("calibration started before --k was checked")

    monkeypatch.setattr(StateReferencedDetector, "calibrate", refuse)
    argv = [
        "reference",
        "--detector",
        str(tmp_path / "maha"),
        "--data",
        str(demos_file),
        "--out",
        str(tmp_path / "ref"),
    ]
    assert run([*argv, "--k", "100000"]) == 2
    err = capsys.readouterr().err
    # 6 calibration episodes of 30 frames, every frame's window: 5 other episodes' 150 windows at most
    assert "--k: got 100000, expected at most 150, the fewest reference windows of a task" in err
    assert run([*argv, "--k", "100000", "--split-calibration"]) == 2
    assert "expected at most 90" in capsys.readouterr().err  # calib1 only: 3 episodes
    monkeypatch.undo()
    assert main([*argv, "--k", "3"]) == 0 and load(tmp_path / "ref" / "model.pt").k == 3


def test_combine_refuses_a_detector_given_twice(tmp_path, capsys):
    from episode_files import fit_mahalanobis

    fit_mahalanobis(tmp_path / "a")
    assert (
        run(
            [
                "combine",
                "--detectors",
                str(tmp_path / "a"),
                str(tmp_path / "a" / "model.pt"),
                "--out",
                str(tmp_path / "c"),
            ]
        )
        == 2
    )
    assert "is given twice" in capsys.readouterr().err and not (tmp_path / "c").exists()
    assert (
        run(
            ["combine", "--detectors", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "c")]
        )
        == 2
    )
    assert "b/model.pt: no such file" in capsys.readouterr().err


def test_train_detector_is_the_library_function_behind_the_command(demos_file, tmp_path):
    from rcnf_gym.detectors.training import CalibrationOptions, train_detector

    lines = []
    det = train_detector(
        "knn",
        demos_file,
        tmp_path / "knn",
        config={"k": 2},
        calibration=CalibrationOptions(alpha=0.1),
        log=lines.append,
    )
    assert det.k == 2 and load(tmp_path / "knn" / "model.pt").calibration["alpha"] == 0.1
    saved = json.loads((tmp_path / "knn" / "train_config.json").read_text())  # the resolved settings
    assert saved["kind"] == "knn" and saved["settings"] == {"window": 12, "k": 2, "max_reference": 5000}
    assert saved["calibration"]["alpha"] == 0.1 and saved["options"]["seed"] == 0
    assert lines[0].startswith("training knn on ") and any(
        line.startswith("thresholds (alpha=0.1") for line in lines
    )
    per_task = train_detector("mahalanobis", demos_file, tmp_path / "pt", per_task=True, log=lines.append)
    assert per_task.kind == "per_task" and per_task.tasks == ["TASK_A"]

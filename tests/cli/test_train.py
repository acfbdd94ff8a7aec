"""``train`` (every kind), ``calibrate``, ``reference``, ``combine`` and the ``train-baseline``
alias, with a stand-in for rcnf_gym.data.demos where the data does not matter."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from rcnf_gym.cli import build_parser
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

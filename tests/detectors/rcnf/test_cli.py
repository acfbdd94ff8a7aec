"""``train`` and ``calibrate`` subcommands, with a stand-in for rcnf_gym.data.demos."""

from __future__ import annotations

import argparse
import sys
import types

import pytest

from rcnf_gym.detectors import load
from rcnf_gym.detectors.rcnf.cli import add_calibrate_parser, add_train_parser


@pytest.fixture
def parser():
    p = argparse.ArgumentParser(prog="rcnf-gym")
    sub = p.add_subparsers()
    add_train_parser(sub)
    add_calibrate_parser(sub)
    return p


@pytest.fixture
def demos(monkeypatch, toy_windows, tmp_path):
    """A fake demos module: open_window_splits returns toy splits and records its arguments."""
    calls = []

    def open_window_splits(path, window, stride):
        calls.append((str(path), window, stride))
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
    assert calls == [(str(data), 6, 1)]
    det = load(out / "model.pt")
    assert det.config.window == 6 and len(det.history) == 2
    assert set(det.thresholds) == {"task_right", "task_up"} and det.calibration["alpha"] == 0.05
    assert "thresholds (alpha=0.05)" in capsys.readouterr().out

    args = parser.parse_args(["calibrate", "--model", str(out / "model.pt"), "--data", str(data), "--alpha", "0.2",
                              "--out", str(tmp_path / "cal.pt"), "--stride", "2"])  # fmt: skip
    assert args.func(args) == 0
    assert calls[-1] == (str(data), 6, 2)  # the window comes from the model
    recal = load(tmp_path / "cal.pt")
    assert recal.calibration["alpha"] == 0.2
    for key in det.thresholds:
        assert recal.thresholds[key] <= det.thresholds[key]  # a lower quantile of the same scores


def test_ablation_flag_and_missing_file(parser, demos, tmp_path):
    args = parser.parse_args(["train", "--data", str(tmp_path / "none.h5"), "--ablation", "no_robot_state"])
    assert args.ablation == "no_robot_state"
    with pytest.raises(SystemExit, match="no demonstrations file at"):
        args.func(args)
    with pytest.raises(SystemExit):
        parser.parse_args(["train", "--data", "x.h5", "--ablation", "no_such_thing"])

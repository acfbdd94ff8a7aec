"""Training: the files a run writes, resuming to the same weights, and refusing what does not fit."""

from __future__ import annotations

import json

import pytest
import torch
from episode_files import write_demos
from policy_files import BOOK, TINY, tiny_policy

from rcnf_gym.policies import PolicyConfig, PolicyTraining, load_policy, train_policy
from rcnf_gym.policies import training as training_module


def test_a_run_writes_the_policy_its_last_epoch_and_its_log(tmp_path):
    out = tiny_policy(tmp_path, epochs=3)
    log = json.loads((out / "train_log.json").read_text())
    assert [row["epoch"] for row in log] == [1, 2, 3]
    assert all(row["val_loss"] > 0 for row in log)
    assert torch.load(out / "last.pt", weights_only=True)["epoch"] == 3
    policy = load_policy(out)
    assert policy.vocabulary == sorted(policy.vocabulary) and BOOK in policy.vocabulary
    assert policy.num_points == 64 and policy.history == log


def test_resume_goes_on_to_the_weights_of_an_uninterrupted_run(tmp_path, monkeypatch):
    demos = write_demos(tmp_path / "d.h5", length=20, tasks=(BOOK,))
    config, training = PolicyConfig(**TINY), PolicyTraining(epochs=3, batch_size=16)
    quiet = dict(progress=False, log=lambda s: None)
    straight = train_policy(demos, tmp_path / "a", config, training, **quiet)

    calls = {"n": 0}
    real = training_module.validation_loss

    def stop_in_epoch_two(*args):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(training_module, "validation_loss", stop_in_epoch_two)
    with pytest.raises(KeyboardInterrupt):
        train_policy(demos, tmp_path / "b", config, training, **quiet)
    assert torch.load(tmp_path / "b" / "last.pt", weights_only=True)["epoch"] == 1
    monkeypatch.setattr(training_module, "validation_loss", real)
    resumed = train_policy(demos, tmp_path / "b", config, training, resume=True, **quiet)
    a, b = torch.load(straight, weights_only=True), torch.load(resumed, weights_only=True)
    for key, value in a["model"].items():
        torch.testing.assert_close(b["model"][key], value, rtol=0, atol=0)
    assert [r["epoch"] for r in b["history"]] == [1, 2, 3]


def test_resume_with_other_settings_is_refused(tmp_path):
    out = tiny_policy(tmp_path, epochs=1)
    demos = tmp_path / "demos.h5"
    with pytest.raises(ValueError, match="cannot resume .* its config"):
        train_policy(
            demos,
            out,
            PolicyConfig(**(TINY | {"chunk": 6})),
            PolicyTraining(epochs=1, batch_size=32),
            resume=True,
            progress=False,
        )


def test_no_training_episodes_is_a_clear_error(tmp_path):
    demos = write_demos(tmp_path / "d.h5", length=10, tasks=(BOOK,), splits={"val": 1})
    with pytest.raises(ValueError, match="no successful training episodes"):
        train_policy(demos, tmp_path / "p", PolicyConfig(**TINY), PolicyTraining(epochs=1), progress=False)


def test_bad_settings_name_the_value():
    with pytest.raises(ValueError, match="execute=5 > chunk=4"):
        PolicyConfig(chunk=4, execute=5)
    with pytest.raises(ValueError, match="unknown policy settings \\['width'\\]"):
        PolicyConfig.from_dict({"width": 3})

"""The trainer: two stages, per-epoch atomic checkpoints, exact resume, fixed seed."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from rcnf_gym.detectors.base import read_checkpoint
from rcnf_gym.detectors.rcnf.detector import RCNFDetector
from rcnf_gym.detectors.rcnf.train import TrainConfig

SIZES = dict(window=6, num_points=8, flow_steps=1, hidden=8, heads=2)
FIT = dict(epochs=4, batch_size=16, stage2_epoch=2, progress=False)


class Interrupted(Exception):
    pass


class FailingAfter:
    """Wraps a dataset; raises on the ``n``-th batch to simulate a crash mid-training."""

    def __init__(self, ds, n):
        self.ds, self.n, self.tasks, self.prompts = ds, n, ds.tasks, ds.prompts

    def __len__(self):
        return len(self.ds)

    def __getitem__(self, i):
        return self.ds[i]

    def get_batch(self, idx):
        self.n -= 1
        if self.n < 0:
            raise Interrupted
        return self.ds.get_batch(idx)


def _weights(det):
    return {k: v.clone() for k, v in det.model.state_dict().items()}


def _equal(a, b):
    return all(torch.equal(a[k], b[k]) for k in a)


def test_two_stages_checkpoints_and_outputs(toy_windows, tmp_path):
    train, val = toy_windows(n_episodes=3), toy_windows(n_episodes=1, seed=1)
    det = RCNFDetector(**SIZES).fit(train, val, out_dir=tmp_path, **FIT)
    assert [h["stage"] for h in det.history] == [1, 1, 2, 2]
    assert all(h["val_loss"] is not None and np.isfinite(h["train_loss"]) for h in det.history)
    assert det.history[-1]["train_loss"] < det.history[0]["train_loss"]
    assert det.history[2]["lr"] < det.history[0]["lr"]  # cosine schedule
    assert {p.name for p in tmp_path.iterdir()} == {
        "last.pt",
        "best.pt",
        "model.pt",
        "history.json",
        "loss.png",
    }
    last = read_checkpoint(tmp_path / "last.pt", kind="rcnf")
    assert last["training"]["epoch"] == 3 and last["training"]["weights"].shape == (len(train),)
    assert "training" not in read_checkpoint(tmp_path / "model.pt")
    assert len(json.loads((tmp_path / "history.json").read_text())) == 4
    assert (tmp_path / "loss.png").read_bytes()[:4] == b"\x89PNG"


def test_resume_after_a_crash_gives_the_uninterrupted_weights(toy_windows, tmp_path):
    train = toy_windows(n_episodes=3)
    batches_per_epoch = -(-len(train) // FIT["batch_size"])
    straight = RCNFDetector(**SIZES).fit(train, **FIT)
    crashed = RCNFDetector(**SIZES)
    with pytest.raises(Interrupted):  # dies in epoch 3 (stage 2), after 2 checkpoints
        crashed.fit(FailingAfter(train, 2 * batches_per_epoch + 1), out_dir=tmp_path, **FIT)
    assert read_checkpoint(tmp_path / "last.pt")["training"]["epoch"] == 1
    resumed = RCNFDetector(**SIZES).fit(train, out_dir=tmp_path, resume=True, **FIT)
    assert [h["epoch"] for h in resumed.history] == [0, 1, 2, 3]
    assert _equal(_weights(resumed), _weights(straight))


def test_fixed_seed_reproduces_and_another_seed_differs(toy_windows):
    train = toy_windows(n_episodes=2)
    kw = {**FIT, "epochs": 1}
    a = _weights(RCNFDetector(**SIZES).fit(train, seed=7, **kw))
    b = _weights(RCNFDetector(**SIZES).fit(train, seed=7, **kw))
    c = _weights(RCNFDetector(**SIZES).fit(train, seed=8, **kw))
    assert _equal(a, b) and not _equal(a, c)


def test_resume_refuses_new_tasks_and_needs_out_dir(toy_windows, tmp_path):
    train = toy_windows(n_episodes=1)
    RCNFDetector(**SIZES).fit(train, out_dir=tmp_path, **{**FIT, "epochs": 1})
    other = toy_windows(n_episodes=1)
    other.tasks = [*other.tasks, "task_new"]
    with pytest.raises(ValueError, match=r"tasks \['task_new'\] unknown"):
        RCNFDetector(**SIZES).fit(other, out_dir=tmp_path, resume=True, **FIT)
    with pytest.raises(ValueError, match="resume=True needs out_dir"):
        RCNFDetector(**SIZES).fit(train, resume=True, **FIT)


def test_resume_refuses_a_checkpoint_of_another_config(toy_windows, tmp_path):
    train = toy_windows(n_episodes=1)
    RCNFDetector(**SIZES).fit(train, out_dir=tmp_path, **{**FIT, "epochs": 1})
    wider = {**SIZES, "hidden": 2 * SIZES["hidden"]}
    with pytest.raises(ValueError, match=rf"hidden={wider['hidden']} \(saved: {SIZES['hidden']}\)"):
        RCNFDetector(**wider).fit(train, out_dir=tmp_path, resume=True, **FIT)


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error on machines without CUDA")
def test_cuda_without_a_gpu_is_a_clear_error():
    with pytest.raises(RuntimeError, match="device='cuda' was asked for but torch sees no CUDA device"):
        TrainConfig(device="cuda")


def test_data_that_does_not_fit_the_model_is_refused_before_training(toy_windows):
    with pytest.raises(
        ValueError, match=r"points of shape \(6, 8, 2\) but the model expects \(T=6, N=64, 2\)"
    ):
        RCNFDetector(window=6).fit(toy_windows(n_episodes=1), **FIT)

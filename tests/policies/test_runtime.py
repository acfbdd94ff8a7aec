"""The trained policy at run time: actions, its chunk schedule, its checks, its factory."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch
from policy_files import BOOK, MUGS, tiny_policy

from rcnf_gym.policies import PolicyCheckpointError, PolicyFactory, load_policy


@pytest.fixture(scope="module")
def policy_run(tmp_path_factory):
    return tiny_policy(tmp_path_factory.mktemp("policy"))


def obs(rng, num_points=64):
    return {
        "robot_state": rng.normal(size=16).astype(np.float32),
        "points": rng.uniform(-1, 1, (num_points, 2)).astype(np.float32),
    }


def test_actions_are_bounded_with_a_binary_gripper_and_replanned_every_execute_steps(policy_run, monkeypatch):
    trained = load_policy(policy_run)
    policy = trained.for_task(5)
    calls = []
    real = trained.net.predict
    monkeypatch.setattr(trained.net, "predict", lambda *a: calls.append(1) or real(*a))
    rng = np.random.default_rng(0)
    actions = np.stack([policy(obs(rng), {"task_name": BOOK, "is_success": False}) for _ in range(7)])
    assert actions.shape == (7, 7) and actions.dtype == np.float32
    assert np.all(np.abs(actions[:, :6]) <= 1) and set(np.unique(actions[:, 6])) <= {-1.0, 1.0}
    assert len(calls) == 4  # execute=2: steps 0, 2, 4, 6
    assert policy.phase == "act" and not policy.done


def test_done_once_the_env_reports_success_then_it_holds_still(policy_run):
    policy = load_policy(policy_run).for_task(BOOK)
    rng = np.random.default_rng(1)
    first = policy(obs(rng), {"is_success": False})
    held = policy(obs(rng), {"is_success": True})
    assert policy.done and policy.phase == "done"
    np.testing.assert_array_equal(held[:6], 0)
    assert held[6] == first[6]
    policy.reset(3)
    assert not policy.done


def test_the_same_seed_gives_the_same_episode(policy_run):
    trained = load_policy(policy_run)
    a, b = trained.for_task(5, seed=4), trained.for_task(5, seed=4)
    for k in range(5):
        o = obs(np.random.default_rng(k))
        np.testing.assert_array_equal(a(o, {}), b(o, {}))


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        ({"robot_state": np.zeros(9)}, r"robot_state \(9,\) .* trained on \(16,\)"),
        ({"points": np.zeros((32, 2))}, r"points \(32, 2\); .* \(64, 2\)"),
        ({"points": np.full((64, 2), np.nan)}, "NaN or infinite"),
    ],
)
def test_observations_it_was_not_trained_on_are_refused(policy_run, bad, message):
    policy = load_policy(policy_run).for_task(5)
    with pytest.raises(ValueError, match=message):
        policy(obs(np.random.default_rng(0)) | bad, {})
    with pytest.raises(ValueError, match="lacks \\['points'\\]"):
        policy({"robot_state": np.zeros(16)}, {})


def test_other_tasks_are_refused(policy_run):
    trained = load_policy(policy_run)
    with pytest.raises(ValueError, match="trained on tasks .* not task 0"):
        trained.for_task(0)
    policy = trained.for_task(5)
    with pytest.raises(ValueError, match="acts for task .*back_compartment.*but the env runs .*microwave"):
        policy(obs(np.random.default_rng(0)), {"task_name": MUGS})


def test_factory_is_picklable_and_gives_the_policy_of_the_task(policy_run):
    factory = pickle.loads(pickle.dumps(PolicyFactory(policy_run)))
    policy = factory(9, 0)
    assert policy.task_name == MUGS
    direct = load_policy(policy_run).for_task(9, 0)
    o = obs(np.random.default_rng(2))
    np.testing.assert_array_equal(policy(o, {}), direct(o, {}))


def test_missing_corrupt_and_wrong_kind_checkpoints(tmp_path, policy_run):
    with pytest.raises(FileNotFoundError, match="no policy checkpoint .*train-policy"):
        load_policy(tmp_path / "nothing")
    broken = tmp_path / "broken.pt"
    broken.write_bytes((policy_run / "policy.pt").read_bytes()[:200])
    with pytest.raises(PolicyCheckpointError, match="corrupt or truncated"):
        load_policy(broken)
    detector = tmp_path / "detector.pt"
    torch.save({"kind": "mahalanobis", "format_version": 1}, detector)
    with pytest.raises(PolicyCheckpointError, match="kind is 'mahalanobis'.*rcnf_gym.detectors.load"):
        load_policy(detector)
    newer = torch.load(policy_run / "policy.pt", weights_only=True)
    newer["format_version"] = 99
    torch.save(newer, tmp_path / "newer.pt")
    with pytest.raises(PolicyCheckpointError, match="format_version 99"):
        load_policy(tmp_path / "newer.pt")

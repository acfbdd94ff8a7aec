"""Relocate really moves the object of interest to a free spot on its support, under the real experts."""

from __future__ import annotations

import time

import numpy as np
import pytest

from rcnf_gym.anomalies.relocate import Relocate
from rcnf_gym.envs.tasks import INDEXED_TASKS
from rcnf_gym.experts import make_expert
from rcnf_gym.wrappers import AnomalyInjectionWrapper

SEED, INIT = 0, 41


def run(env, task: int, seed: int, init_state_id: int, horizon: int = 520) -> dict:
    """Roll the task's expert; per-frame poses of every object, labels, the last info, wall time."""
    t0 = time.perf_counter()
    expert = make_expert(task, seed=seed)
    obs, info = env.reset(seed=seed, options={"init_state_id": init_state_id})
    poses, labels = [info["object_poses"]], [info.get("anomaly_label", 0)]
    for _ in range(horizon):
        obs, _, terminated, truncated, info = env.step(expert(obs, info))
        poses.append(info["object_poses"])
        labels.append(info.get("anomaly_label", 0))
        if terminated or truncated or expert.done:
            break
    return {"poses": poses, "labels": np.array(labels), "info": info, "wall_s": time.perf_counter() - t0}


def check_relocation(env, rollout: dict) -> dict:
    """The three facts of the outcome, measured here again from the frames; returns the outcome."""
    outcome = env.anomaly_outcome()
    t, name = rollout["info"]["t_anomaly"], env.anomaly.target
    assert t > 0 and rollout["labels"][:t].sum() == 0 and rollout["labels"][t:].all()
    assert outcome["verified"] is True, outcome
    before, after = rollout["poses"][t - 1][name], rollout["poses"][t + env.anomaly.settle_steps][name]
    assert np.linalg.norm(after[:2] - before[:2]) >= 0.08  # moved at least 8 cm in the support plane
    assert abs(after[2] - before[2]) < 0.01  # on the same support, not dropped or stacked
    assert np.allclose(after[3:], before[3:], atol=0.02) or np.allclose(after[3:], -before[3:], atol=0.02)
    assert outcome["speed_mps"] < 0.05 and outcome["penetration_m"] <= 0.005
    return outcome


def test_relocate_arguments_are_validated():
    with pytest.raises(ValueError, match="distance=\\(0.05, 0.1\\)"):
        Relocate(distance=(0.05, 0.1))
    with pytest.raises(ValueError, match="candidates=0"):
        Relocate(candidates=0)
    with pytest.raises(ValueError, match="near=-1"):
        Relocate(near=-1)
    assert all(Relocate.applies_to(t) for t in INDEXED_TASKS)


def test_relocate_moves_the_book_before_the_grasp_and_the_expert_misses_it(book_env):
    normal = run(book_env, 5, SEED, INIT)
    env = AnomalyInjectionWrapper(book_env, Relocate())
    rollout = run(env, 5, SEED, INIT)
    check_relocation(env, rollout)
    t = rollout["info"]["t_anomaly"]
    book = np.array([p["black_book_1"][:3] for p in rollout["poses"]])
    assert book[:t, 2].max() - book[0, 2] < 0.01  # it was not lifted before the move
    assert normal["info"]["is_success"] and not rollout["info"]["is_success"]  # the plan no longer fits
    params = env.anomaly_params()
    assert params["target"] == "black_book_1" and 0.10 <= params["distance"] <= 0.18
    assert np.linalg.norm(np.array(params["place"][:2]) - book[t - 1, :2]) >= 0.08
    env.reset(seed=1)  # the margins raised for the free-spot test are back, nothing else changed
    assert book_env.snapshot.changed_fields() == []
    assert env.anomaly_outcome() == {"verified": None, "reason": "the anomaly never started"}


def test_relocate_on_fetch_moves_the_cube_which_the_expert_follows():
    from rcnf_gym.envs.fetch_env import FetchPickPlaceEnv

    env = AnomalyInjectionWrapper(FetchPickPlaceEnv(), Relocate())
    try:
        verified = 0
        for init in (42, 43, 46):
            rollout = run(env, 13, init, init, horizon=100)
            check_relocation(env, rollout)
            verified += 1
        assert verified == 3
    finally:
        env.close()


@pytest.mark.slow
@pytest.mark.parametrize("task", [0, 3, 4, 8])
def test_relocate_sweep(task):
    """Every relocation on init states 40-44 is verified; the expert's plan then mostly fails."""
    from rcnf_gym.envs.libero_env import LiberoEnv

    env = AnomalyInjectionWrapper(LiberoEnv(task=task), Relocate())
    try:
        results = []
        for init in range(40, 45):
            rollout = run(env, task, init, init)
            outcome = check_relocation(env, rollout)
            results.append((init, outcome["shift_m"], rollout["info"]["is_success"], rollout["wall_s"]))
        successes = sum(r[2] for r in results)
        print(
            f"\nrelocate task {task}: verified 5/5, expert success {successes}/5, "
            f"wall {sum(r[3] for r in results):.0f} s; (init, shift, success): {[r[:3] for r in results]}"
        )
        assert successes <= 2
    finally:
        env.close()

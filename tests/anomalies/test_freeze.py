"""Freeze really stalls the arm mid-task in the real scenes, under the real experts, and the task goes on."""

from __future__ import annotations

import time

import numpy as np
import pytest

from rcnf_gym.anomalies.freeze import Freeze
from rcnf_gym.envs.adapter import eef_position
from rcnf_gym.envs.tasks import FETCH_TASK_INDEX, INDEXED_TASKS
from rcnf_gym.experts import make_expert
from rcnf_gym.wrappers import AnomalyInjectionWrapper

SEED, INIT = 0, 41
IDLE_STEPS = 10  # steps after the expert is done, before LIBERO's success is read


def run(env, task: int, seed: int, init_state_id: int, horizon: int = 520) -> dict:
    """Roll the task's expert to its end (plus a few idle steps): per-frame eef, actions sent, labels."""
    t0 = time.perf_counter()
    expert = make_expert(task, seed=seed)
    obs, info = env.reset(seed=seed, options={"init_state_id": init_state_id})
    eef, labels, active, sent = [eef_position(obs)], [info["anomaly_label"]], [info["anomaly_active"]], []
    idle = 0
    for _ in range(horizon):
        action = expert(obs, info)
        obs, _, _, truncated, info = env.step(action)
        sent.append(np.asarray(action, dtype=np.float64))
        eef.append(eef_position(obs))
        labels.append(info["anomaly_label"])
        active.append(info["anomaly_active"])
        idle += expert.done
        if truncated or idle > IDLE_STEPS:
            break
    return {
        "eef": np.array(eef),
        "labels": np.array(labels),
        "active": np.array(active),
        "info": info,
        "done": expert.done,
        "wall_s": time.perf_counter() - t0,
    }


def check_stall(env, rollout: dict) -> dict:
    """The stall, measured again from the frames: the grip site stays put for k frames, then moves on."""
    outcome = env.anomaly_outcome()
    t, k = rollout["info"]["t_anomaly"], env.anomaly.k
    assert t > 0 and rollout["labels"][:t].sum() == 0 and rollout["labels"][t:].all()
    assert outcome["verified"] is True and outcome["duration"] == k == outcome["frozen_steps"], outcome
    eef = rollout["eef"]
    held = eef[t - 1]  # where the grip site was when the stall began
    assert np.linalg.norm(eef[t : t + k] - held, axis=1).max() < 0.02
    assert rollout["active"][t : t + k].all() and not rollout["active"][t + k :].any()
    assert np.linalg.norm(eef[-1] - held) > 0.05  # after the stall the policy moved the arm on
    return outcome


def test_freeze_arguments_are_validated():
    for bad in [(0, 5), (5, 2), (2.5, 3), 5, (True, 3)]:
        with pytest.raises(ValueError, match="duration="):
            Freeze(duration=bad)
    with pytest.raises(ValueError, match="hold='still'"):
        Freeze(hold="still")
    with pytest.raises(ValueError, match="delay="):
        Freeze(delay=(3, 1))
    assert Freeze().duration_window == (20, 60) and Freeze(duration=(7, 7)).duration_window == (7, 7)
    assert all(Freeze.applies_to(t) for t in INDEXED_TASKS)


def test_freeze_stalls_the_book_in_the_air_and_the_task_still_succeeds(book_env):
    env = AnomalyInjectionWrapper(book_env, Freeze(duration=(45, 45)))
    rollout = run(env, 5, SEED, INIT)
    outcome = check_stall(env, rollout)
    assert outcome["max_displacement_m"] < 0.01  # measured: about 6 mm on the book task
    assert env.anomaly.gripper == (6, 1.0)  # the gripper stayed commanded closed: the book stayed held
    assert rollout["done"] and rollout["info"]["is_success"]
    env.reset(seed=1)  # a freeze changes nothing in the simulation; nothing to restore
    assert book_env.snapshot.changed_fields() == [] and not env.anomaly.active


def test_zero_motion_hold_drifts_more_than_the_reach_hold_on_fetch():
    from rcnf_gym.envs.fetch_env import FetchPickPlaceEnv

    base = FetchPickPlaceEnv(terminate_on_success=False, horizon=None)
    try:
        moves = {}
        for hold in ("reach", "zero"):
            env = AnomalyInjectionWrapper(base, Freeze(duration=(58, 58), hold=hold))
            run(env, FETCH_TASK_INDEX, seed=4, init_state_id=4, horizon=200)
            moves[hold] = env.anomaly_outcome()["max_displacement_m"]
        assert moves["reach"] < 0.005 < moves["zero"]  # measured 3 mm and 20 mm
    finally:
        base.close()


def sweep(env, task: int, inits: list[int], seed_base: int = 0) -> dict:
    """Freeze episodes over init states: verified stalls, and where LIBERO's (Fetch's) success held."""
    results = {}
    for init in inits:
        rollout = run(env, task, seed_base + init, init, horizon=520 if task != FETCH_TASK_INDEX else 200)
        outcome = check_stall(env, rollout)
        results[init] = {
            "success": bool(rollout["info"]["is_success"]),
            "move_m": outcome["max_displacement_m"],
            "k": outcome["duration"],
            "wall_s": round(rollout["wall_s"], 1),
        }
    print(f"freeze task {task}: {results}")
    return results


@pytest.mark.slow
@pytest.mark.parametrize("task", [0, 5, 6])
def test_freeze_sweep_on_libero_tasks(task):
    from rcnf_gym.envs.libero_env import LiberoEnv

    base = LiberoEnv(task=task, terminate_on_success=False)
    try:
        results = sweep(AnomalyInjectionWrapper(base, Freeze()), task, [40, 41, 42, 43])
    finally:
        base.close()
    assert sum(r["success"] for r in results.values()) >= 3, results


@pytest.mark.slow
def test_freeze_sweep_on_fetch():
    from rcnf_gym.envs.fetch_env import FetchPickPlaceEnv

    base = FetchPickPlaceEnv(terminate_on_success=False, horizon=None)  # the stall needs more than 100 steps
    try:
        results = sweep(AnomalyInjectionWrapper(base, Freeze()), FETCH_TASK_INDEX, list(range(40, 50)))
    finally:
        base.close()
    assert all(r["success"] for r in results.values()), results

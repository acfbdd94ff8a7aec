"""Fixture change: the drawer, the microwave door, the stove knob move back midway, under the real experts."""

from __future__ import annotations

import time

import numpy as np
import pytest

from rcnf_gym.anomalies.fixture_change import FIXTURE_GOALS, FixtureChange
from rcnf_gym.envs.tasks import INDEXED_TASKS
from rcnf_gym.experts import make_expert
from rcnf_gym.wrappers import AnomalyInjectionWrapper


def run(env, task: int, seed: int, init_state_id: int) -> dict:
    """Roll the task's expert; per-frame joint values, labels, the last info, wall time."""
    t0 = time.perf_counter()
    joint = FIXTURE_GOALS[task].joint
    expert = make_expert(task, seed=seed)
    obs, info = env.reset(seed=seed, options={"init_state_id": init_state_id})
    q, labels = [info["articulations"][joint]], [info.get("anomaly_label", 0)]
    for _ in range(520):
        obs, _, terminated, truncated, info = env.step(expert(obs, info))
        q.append(info["articulations"][joint])
        labels.append(info.get("anomaly_label", 0))
        if terminated or truncated or expert.done:
            break
    return {"q": np.array(q), "labels": np.array(labels), "info": info, "wall_s": time.perf_counter() - t0}


def check_change(env, task: int, rollout: dict) -> dict:
    goal, outcome = FIXTURE_GOALS[task], env.anomaly_outcome()
    t, q = rollout["info"]["t_anomaly"], rollout["q"]
    assert t > 0 and rollout["labels"][:t].sum() == 0 and rollout["labels"][t:].all()
    assert outcome["verified"] is True and outcome["joint"] == goal.joint, outcome
    assert outcome["final"] == pytest.approx(rollout["info"]["articulations"][goal.joint], abs=1e-4)
    assert not goal.in_state(q[t - 1])  # the task's state (on / open) when it started
    assert goal.in_state(q[-1]) and abs(q[-1] - goal.end) <= 0.01  # and it ended where the anomaly put it
    assert not rollout["info"]["is_success"]
    return outcome


def test_fixture_change_applies_only_to_the_tasks_with_such_a_fixture(book_env):
    assert [t.index for t in INDEXED_TASKS if FixtureChange.applies_to(t)] == [2, 3, 8, 9]
    env = AnomalyInjectionWrapper(book_env, FixtureChange())
    with pytest.raises(ValueError, match=r"'fixture_change' does not apply to task 5 .*\[2, 3, 8, 9\]"):
        env.reset(seed=0)


def test_fixture_change_arguments_are_validated():
    with pytest.raises(ValueError, match="ramp_steps=0"):
        FixtureChange(ramp_steps=0)
    with pytest.raises(ValueError, match="frequency=0"):
        FixtureChange(frequency=0)


def test_microwave_door_swings_shut_before_the_mug_is_in(microwave_env):
    base = microwave_env
    env = AnomalyInjectionWrapper(base, FixtureChange(delay=(0, 0)))
    rollout = run(env, 9, 40, 40)
    check_change(env, 9, rollout)
    t, q = rollout["info"]["t_anomaly"], rollout["q"]
    assert q[t] < -0.5 and q[t + 5] < -0.3  # a motion over several steps, not a teleport
    assert (q[t + 20 :] > -0.005).all()  # shut within the ramp, and it stays shut
    adr = base.articulation_qpos_adr["microwave_1_microjoint"]
    # the door's spring: stiffness, damping and its reference, all in the env's model snapshot
    assert base.snapshot.changed_fields() == ["dof_damping", "jnt_stiffness", "qpos_spring"]
    env.reset(seed=1, options={"init_state_id": 40})
    assert base.snapshot.changed_fields() == [] and base.model.qpos_spring[adr] == 0.0
    assert base.model.jnt_stiffness.max() == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("task", [2, 3, 8, 9])
def test_fixture_change_sweep(task):
    """On init states 40-44 the fixture always ends where the anomaly put it, and the task fails."""
    from rcnf_gym.envs.libero_env import LiberoEnv

    env = AnomalyInjectionWrapper(LiberoEnv(task=task), FixtureChange())
    try:
        results = []
        for init in range(40, 45):
            rollout = run(env, task, init, init)
            outcome = check_change(env, task, rollout)
            results.append((init, rollout["info"]["t_anomaly"], outcome["final"], rollout["wall_s"]))
        print(
            f"\nfixture_change task {task}: verified 5/5, expert success 0/5, "
            f"wall {sum(r[3] for r in results):.0f} s; (init, t_anomaly, final): {[r[:3] for r in results]}"
        )
    finally:
        env.close()

"""The basket expert: two objects into the basket (tasks 0, 1 and 7).

The default tests run one real LIBERO episode per task (a scene build ~7-10 s, an episode
~15-25 s); the sweeps over the 50 init states are ``slow``.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from rcnf_gym.envs.tasks import resolve_task
from rcnf_gym.experts import make_expert
from rcnf_gym.experts.base import PHASES

TASKS = (0, 1, 7)
IDLE_STEPS = 10
MAX_EXPERT_STEPS = 470
PREFIX = 100
ONE_OBJECT = ["approach", "grasp", "lift", "transport", "place", "release", "retreat"]


def run_episode(env, task: int, init_state_id: int, seed: int, max_steps: int | None = None) -> dict:
    """Run the expert to its end (or ``max_steps``), then idle; what the tests check."""
    obs, info = env.reset(seed=seed, options={"init_state_id": init_state_id})
    expert = make_expert(task, seed=seed)
    actions, phases, objects = [], [], []
    limit = 520 if max_steps is None else max_steps
    while len(actions) < limit:
        action = expert(obs, info)
        if expert.done:
            break
        actions.append(action)
        phases.append(expert.phase)
        objects.append(expert.current_object)
        obs, _, _, _, info = env.step(action)
    steps = len(actions)
    if max_steps is None:
        for _ in range(IDLE_STEPS):
            obs, _, _, _, info = env.step(expert(obs, info))
    return {
        "success": bool(info["is_success"]),
        "steps": steps,
        "done": expert.done,
        "actions": np.array(actions),
        "phases": phases,
        "objects": objects,
    }


def make_env(task: int):
    from rcnf_gym.envs.libero_env import LiberoEnv

    return LiberoEnv(task=task, terminate_on_success=False)


@pytest.fixture(scope="module", params=TASKS, ids=[f"task{t}" for t in TASKS])
def episode(request):
    task = request.param
    env = make_env(task)
    try:
        full = run_episode(env, task, init_state_id=0, seed=0)
        again = run_episode(env, task, init_state_id=0, seed=0, max_steps=PREFIX)
    finally:
        env.close()
    return task, full, again


def test_expert_solves_the_task_and_ends_in_time(episode):
    task, ep, _ = episode
    assert ep["done"] and ep["steps"] <= MAX_EXPERT_STEPS, ep["steps"]
    assert ep["success"], f"task {task}: LIBERO's success false after both releases, retreat and idling"


def test_phases_follow_the_plan(episode):
    task, ep, _ = episode
    assert set(ep["phases"]) <= set(PHASES)
    assert [k for k, _ in itertools.groupby(ep["phases"])] == ONE_OBJECT * 2
    grasped = [o for o, p in zip(ep["objects"], ep["phases"], strict=True) if p == "grasp"]
    first, second = (k for k, _ in itertools.groupby(grasped))
    expected = {n for n in resolve_task(task).object_names if n != "basket_1"}
    assert {first, second} == expected


def test_same_seed_gives_the_same_actions(episode):
    _, ep, again = episode
    assert len(again["actions"]) == PREFIX
    np.testing.assert_array_equal(again["actions"], ep["actions"][:PREFIX])


def test_params_are_seeded():
    a, b, c = make_expert(1, seed=3), make_expert(1, seed=3), make_expert(1, seed=4)
    assert a.params == b.params and a.params != c.params


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS, ids=[f"task{t}" for t in TASKS])
def test_success_rate_over_all_init_states(task):
    env = make_env(task)
    try:
        results = {i: run_episode(env, task, init_state_id=i, seed=i) for i in range(50)}
    finally:
        env.close()
    failed = {i: r["steps"] for i, r in results.items() if not (r["success"] and r["done"])}
    assert len(failed) <= 1, f"task {task}: failed init states (steps) {failed}"
    assert max(r["steps"] for r in results.values()) <= MAX_EXPERT_STEPS

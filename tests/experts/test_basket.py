"""The basket expert: two objects into the basket (tasks 0, 1 and 7), and one on LIBERO-Object's
floor scene (tasks 200-209).

The default tests run one real LIBERO episode per LIBERO-10 task (a scene build ~7-10 s, an episode
~15-25 s) and two LIBERO-Object ones (a flat box and the tallest bottle); the sweeps over the 50
init states are ``slow``.
"""

from __future__ import annotations

import numpy as np
import pytest
from expert_rollouts import assert_sweep_succeeds, collapse, first_and_prefix, run_episode, sweep
from expert_rollouts import make_task_env as make_scene

from rcnf_gym.envs.tasks import resolve_task
from rcnf_gym.experts import make_expert
from rcnf_gym.experts.base import PHASES

TASKS = (0, 1, 7)
MAX_EXPERT_STEPS = 470
PREFIX = 100
ONE_OBJECT = ["approach", "grasp", "lift", "transport", "place", "release", "retreat"]
OBJECT_TASKS = tuple(range(200, 210))  # LIBERO-Object
OBJECT_MAX_EXPERT_STEPS = 270  # LIBERO-Object's horizon is 280, and 10 idle steps read the success


@pytest.fixture(scope="module", params=TASKS, ids=[f"task{t}" for t in TASKS])
def episode(request):
    return (request.param, *first_and_prefix(request.param, PREFIX))


def test_expert_solves_the_task_and_ends_in_time(episode):
    task, ep, _ = episode
    assert ep["done"] and ep["steps"] <= MAX_EXPERT_STEPS, ep["steps"]
    assert ep["success"], f"task {task}: LIBERO's success false after both releases, retreat and idling"


def test_phases_follow_the_plan(episode):
    task, ep, _ = episode
    assert set(ep["phases"]) <= set(PHASES)
    assert collapse(ep["phases"]) == ONE_OBJECT * 2
    grasped = [o for o, p in zip(ep["objects"], ep["phases"], strict=True) if p == "grasp"]
    first, second = collapse(grasped)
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
    assert_sweep_succeeds(task, MAX_EXPERT_STEPS)


def test_restart_with_both_objects_in_the_basket_plans_nothing_more():
    """A replan after the second drop only releases and rises: nothing is left to pick."""
    expert = make_expert(0, seed=0)
    first, second = expert.objects()
    region = [0.0, 0.2, 0.9, 0.06, 0.06, 0.05]  # centre xyz, half extents
    info = {
        "regions": {"basket_1_contain_region": region},
        "object_poses": {
            "basket_1": [0.0, 0.2, 0.86, 0.7071, 0.0, 0.0, 0.7071],
            first: [0.01, 0.21, 0.9, 1.0, 0.0, 0.0, 0.0],
            second: [-0.01, 0.19, 0.9, 1.0, 0.0, 0.0, 0.0],
        },
    }
    assert expert.plan({}, info) == []
    info["object_poses"][second] = [0.3, -0.1, 0.9, 1.0, 0.0, 0.0, 0.0]  # out of the basket again
    stages = expert.plan({}, info)
    assert stages and {s.obj for s in stages if s.obj} == {second}


@pytest.mark.parametrize("task", [208, 202], ids=["chocolate_pudding", "salad_dressing"])
def test_one_grocery_into_the_basket_on_the_floor_scene(task):
    env = make_scene(task)
    try:
        ep = run_episode(env, task, init_state_id=0, seed=0)
    finally:
        env.close()
    assert ep["done"] and ep["steps"] <= OBJECT_MAX_EXPERT_STEPS, ep["steps"]
    assert ep["success"], f"task {task}: LIBERO's In(item, basket) false after release, retreat and idling"
    assert collapse(ep["phases"]) == ONE_OBJECT
    grasped = {o for o, p in zip(ep["objects"], ep["phases"], strict=True) if p == "grasp"}
    assert grasped == {resolve_task(task).object_names[0]}


@pytest.mark.slow
@pytest.mark.parametrize("task", OBJECT_TASKS)
def test_libero_object_success_rate_over_all_init_states(task):
    results = sweep(task)
    failed = {i: r["steps"] for i, r in results.items() if not r["success"]}
    assert len(failed) <= 1, f"task {task}: failed init states (expert steps) {failed}"  # >= 98%
    assert max(r["steps"] for r in results.values()) <= OBJECT_MAX_EXPERT_STEPS


def test_a_task_s_only_item_goes_to_the_basket_s_centre():
    # LIBERO-Object drops its one item at the centre (3.8 cm off it, the orange juice carton came
    # to rest on the wall in 2 of 50 init states); LIBERO-10's two go to the diagonal slots
    basket_yaw_90 = [0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]
    info = {"object_poses": {"basket_1": np.array([0.0, 0.27, 0.0, *basket_yaw_90])}}
    single = make_expert(209, seed=0)
    (slot,) = single._slots(info, list(single.objects())).values()
    assert np.linalg.norm(slot) <= 0.003 * np.sqrt(2)  # the seeded jitter only
    pair = make_expert(0, seed=0)
    slots = pair._slots(
        {**info, "object_poses": {**info["object_poses"], **_two_items()}}, list(pair.objects())
    )
    assert all(np.linalg.norm(s) > 0.03 for s in slots.values())


def _two_items() -> dict:
    return {
        "alphabet_soup_1": np.array([0.1, 0.1, 0.0, 0, 0, 0, 1]),
        "tomato_sauce_1": np.array([-0.1, 0.0, 0.0, 0, 0, 0, 1]),
    }

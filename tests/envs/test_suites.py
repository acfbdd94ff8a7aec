import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rcnf_gym  # noqa: F401  (registers the ids)
from rcnf_gym.envs.suites import (
    SUITE_HORIZONS,
    SUITES,
    UnknownSuiteError,
    find_suite_task,
    parse_bddl_goal,
    suite_task,
    suite_task_names,
    suite_tasks,
)
from rcnf_gym.envs.tasks import LIBERO10_TASKS, resolve_task, task_by_index

EVERY_TASK = [(suite, k) for suite in SUITES for k in range(len(suite_task_names(suite)))]


def test_every_suite_has_libero_s_task_count_and_unique_indices():
    counts = {suite: len(suite_task_names(suite)) for suite in SUITES}
    assert counts == {
        "libero_spatial": 10,
        "libero_object": 10,
        "libero_goal": 10,
        "libero_10": 10,
        "libero_90": 90,
    }
    indices = [suite_task(suite, k).index for suite, k in EVERY_TASK]
    assert len(set(indices)) == len(indices) == 130


def test_libero_10_keeps_its_table_and_other_suites_are_numbered_by_suite():
    assert suite_tasks("libero_10") == LIBERO10_TASKS
    spatial = suite_task("libero_spatial", 7)
    assert spatial.index == 107 and spatial.suite == "libero_spatial" and spatial.max_steps == 220
    assert task_by_index(107) == spatial
    assert (
        suite_task(
            "libero_90", "STUDY_SCENE1_pick_up_the_book_and_place_it_in_the_left_compartment_of_the_caddy"
        ).index
        == 10
    )
    assert {t.max_steps for t in suite_tasks("libero_goal")} == {SUITE_HORIZONS["libero_goal"]}


def test_objects_of_interest_come_from_the_goal_predicates():
    spatial = suite_task("libero_spatial", "pick up the black bowl on the stove and place it on the plate")
    assert spatial.object_names == ("akita_black_bowl_1", "plate_1") and spatial.fixtures == ("plate_1",)
    drawer = suite_task("libero_goal", "open the middle drawer of the cabinet")
    assert drawer.object_names == ("wooden_cabinet_1",) and drawer.fixtures == ("wooden_cabinet_1",)
    # a region of the table stands for no object: only the plate remains, and it is movable
    push = suite_task("libero_goal", "push the plate to the front of the stove")
    assert push.object_names == ("plate_1",) and push.fixtures == ()
    assert all(o.body == f"{o.name}_main" for o in push.objects)


def test_bddl_without_a_goal_or_objects_is_refused():
    with pytest.raises(ValueError, match="no \\(:goal"):
        parse_bddl_goal("(:objects a_1 - a)")
    with pytest.raises(ValueError, match="names no object"):
        parse_bddl_goal("(:fixtures main_table - table) (:goal (And (On x_1 main_table_region)))")


def test_tasks_resolve_by_suite_index_name_and_prompt():
    by_name = resolve_task("KITCHEN_SCENE3_turn_on_the_stove")
    assert by_name.suite == "libero_90" and by_name.index == 400 + suite_task_names("libero_90").index(
        by_name.name
    )
    assert resolve_task("put the wine bottle on the rack").suite == "libero_goal"
    assert suite_task("libero_object", "3") == suite_task("libero_object", 3)
    assert resolve_task(5) == LIBERO10_TASKS[5]  # a bare index stays LIBERO-10's


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: suite_task("libero_100", 0), "suite='libero_100'; expected one of libero_spatial"),
        (lambda: suite_task("libero_goal", 10), "unknown task 10 of suite 'libero_goal'"),
        (lambda: suite_task("libero_goal", "make coffee"), "unknown task 'make coffee' of suite"),
        (lambda: find_suite_task("pick up the alphabet soup and put it in the basket"), "several tasks"),
        (lambda: task_by_index(150), "unknown task 150"),
    ],
)
def test_bad_suites_and_tasks_are_refused_with_the_valid_ones(call, match):
    with pytest.raises(ValueError, match=match):
        call()
    assert issubclass(UnknownSuiteError, ValueError)


def _check_task(suite: str, k: int, steps: int = 20) -> None:
    env = gym.make("Libero-v0", suite=suite, task=k)
    try:
        check_env(env.unwrapped)
        obs, info = env.reset(seed=0)
        spec = env.unwrapped.spec_task
        assert env.observation_space.contains(obs) and info["task_index"] == spec.index
        if spec.index >= 100:  # a suite task's objects of interest are objects and fixtures of the scene
            assert set(spec.object_names) <= set(info["object_poses"])
        rng = np.random.default_rng(k)
        for _ in range(steps):
            obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 7).astype(np.float32))
            assert env.observation_space.contains(obs)
        assert env.unwrapped.horizon == spec.max_steps
    finally:
        env.close()


@pytest.mark.parametrize(
    "suite, k", [("libero_spatial", 4), ("libero_object", 0), ("libero_goal", 5), ("libero_90", 40)]
)
def test_a_task_of_each_suite_passes_check_env_and_steps(suite, k):
    _check_task(suite, k)


@pytest.mark.slow
@pytest.mark.parametrize("suite, k", EVERY_TASK)
def test_every_task_of_every_suite_passes_check_env_and_steps(suite, k):
    _check_task(suite, k)

"""The mug experts: task 4 (two mugs onto two plates) and task 6 (pudding beside the plate, mug on it)."""

from __future__ import annotations

import numpy as np
import pytest
from expert_rollouts import IDLE_STEPS, assert_sweep_succeeds, collapse, make_task_env, run_episode

from rcnf_gym.experts import make_expert

MAX_STEPS = 520
MUG_TASKS = (4, 6)
EXPECTED_PHASES = [
    "approach", "grasp", "lift", "transport", "place", "release", "retreat",
] * 2  # fmt: skip
GRASPED = {4: ["porcelain_mug_1", "white_yellow_mug_1"], 6: ["chocolate_pudding_1", "porcelain_mug_1"]}


@pytest.fixture(scope="module", params=MUG_TASKS)
def task_env(request):
    """One scene at a time (each costs ~2 GB): pytest finishes one task's tests before the next."""
    env = make_task_env(request.param)
    yield request.param, env
    env.close()


def test_solves_the_task_from_init_state_0(task_env):
    task, env = task_env
    result = run_episode(env, task, init_state_id=0, seed=0)
    assert result["success"], f"task {task}: LIBERO's predicate false after release and retreat"
    assert result["steps"] < MAX_STEPS - IDLE_STEPS
    assert collapse(result["phases"]) == EXPECTED_PHASES
    pairs = collapse(list(zip(result["phases"], result["objects"], strict=True)))
    assert [obj for phase, obj in pairs if phase == "grasp"] == GRASPED[task]


def test_same_seed_same_actions(task_env):
    task, env = task_env
    first = run_episode(env, task, init_state_id=1, seed=7, max_steps=90)["actions"]
    second = run_episode(env, task, init_state_id=1, seed=7, max_steps=90)["actions"]
    other = run_episode(env, task, init_state_id=1, seed=8, max_steps=90)["actions"]
    np.testing.assert_array_equal(first, second)
    assert first.shape != other.shape or not np.array_equal(first, other)


def test_resting_checks():
    from rcnf_gym.experts.mugs import in_region, resting_on

    info = {
        "object_poses": {
            "mug": np.array([0.01, 0.30, 0.443, 0, 0, 0, 1.0]),
            "plate": np.array([0.0, 0.31, 0.439, 0, 0, 0, 1.0]),
        },
        "regions": {"zone": np.array([0.0, 0.3, 0.41, 0.05, 0.05, 0.007])},
    }
    assert resting_on(info, "mug", "plate") and in_region(info, "mug", "zone", 0.47)
    info["object_poses"]["mug"] = np.array([0.01, 0.30, 0.52, 0, 0, 0, 1.0])  # still held above it
    assert not resting_on(info, "mug", "plate") and not in_region(info, "mug", "zone", 0.47)


def test_held_offset_turns_with_the_hand():
    from rcnf_gym.experts.mugs import HeldOffset, finger_quat

    state = np.zeros(16, np.float32)
    state[9:12] = [0.1, 0.2, 0.5]
    state[12:16] = finger_quat(np.pi / 2)  # hand yaw 0
    info = {"object_poses": {"box": np.array([0.1, 0.23, 0.49, 0, 0, 0, 1.0])}}
    offset = HeldOffset("box")
    np.testing.assert_allclose(offset({"robot_state": state}, info), [0.0, -0.03, 0.01], atol=1e-6)
    turned = offset.turned({"robot_state": state}, info, finger_quat(0.0))  # hand yaw +90 deg
    np.testing.assert_allclose(turned, [0.03, 0.0, 0.01], atol=1e-6)


def test_rim_grasp_where_the_handle_grasp_would_hit_the_red_mug():
    """Task 4 init state 6: the yellow mug's handle points at the red mug; the expert grasps the rim."""
    from rcnf_gym.experts.mugs import MUGS, cup_axis, mug_grasp

    info = {
        "object_poses": {
            "white_yellow_mug_1": np.array([-0.072, 0.088, 0.437, 0, 0, -0.7071068, 0.7071068]),
            "red_coffee_mug_1": np.array([-0.178, 0.005, 0.439, 0, 0, -0.7071068, 0.7071068]),
        }
    }
    site, _, kind = mug_grasp(info, "white_yellow_mug_1")
    assert kind == "rim"
    radius = np.linalg.norm(site[:2] - cup_axis(info, "white_yellow_mug_1")[:2])
    assert radius == pytest.approx(MUGS["white_yellow_mug_1"].rim_radius)
    info["object_poses"]["red_coffee_mug_1"] = np.array([-0.40, 0.005, 0.439, 0, 0, -0.7071068, 0.7071068])
    site, finger_yaw, kind = mug_grasp(info, "white_yellow_mug_1")
    assert kind == "handle"
    # handle along world -y (body +x at yaw -90 deg): bar 6.4 cm out, fingers across it (along x)
    np.testing.assert_allclose(site[:2], [-0.072, 0.088 - 0.064], atol=1e-6)
    assert abs(np.sin(finger_yaw)) < 1e-6


def test_restart_skips_the_object_already_in_place(task_env):
    """Restarted once the first object is placed, the expert re-plans only the second one, and succeeds."""
    task, env = task_env
    expert = make_expert(task, seed=3)
    obs, info = env.reset(seed=3, options={"init_state_id": 3})
    first, second = GRASPED[task]
    restarted, grasped_after, idle = False, [], 0
    for _ in range(MAX_STEPS):
        if not restarted and expert.current_object == second:
            expert.restart(obs, info)
            restarted = True
        action = expert(obs, info)
        if restarted and expert.phase == "grasp" and expert.current_object not in grasped_after:
            grasped_after.append(expert.current_object)
        obs, _, _, _, info = env.step(action)
        idle += expert.done
        if idle > IDLE_STEPS:
            break
    assert restarted and grasped_after == [second]
    assert info["is_success"]


@pytest.mark.slow
@pytest.mark.parametrize("task", MUG_TASKS)
def test_sweep_over_init_states_0_to_49(task):
    assert_sweep_succeeds(task, MAX_STEPS - IDLE_STEPS)

"""The microwave expert (task 9): the yellow-and-white mug into the microwave, then close the door."""

from __future__ import annotations

import numpy as np
import pytest
from expert_rollouts import IDLE_STEPS, assert_sweep_succeeds, collapse, make_task_env, run_episode

TASK = 9
MAX_STEPS = 520
EXPECTED_PHASES = [
    "approach", "grasp", "lift", "transport", "place", "release", "retreat", "approach", "push", "retreat",
]  # fmt: skip


@pytest.fixture(scope="module")
def microwave_env():
    env = make_task_env(TASK)
    yield env
    env.close()


def test_puts_the_mug_in_and_closes_the_door(microwave_env):
    result = run_episode(microwave_env, TASK, init_state_id=0, seed=0)
    door = result["info"]["articulations"]["microwave_1_microjoint"]
    assert result["success"], f"LIBERO's predicate false after the retreat (door at {door:.4f})"
    assert door > -0.005
    assert result["steps"] < MAX_STEPS - IDLE_STEPS
    assert collapse(result["phases"]) == EXPECTED_PHASES
    handled = collapse(list(zip(result["phases"], result["objects"], strict=True)))
    assert ("grasp", "white_yellow_mug_1") in handled and ("push", "microwave_1") in handled


def test_same_seed_same_actions(microwave_env):
    first = run_episode(microwave_env, TASK, init_state_id=2, seed=3, max_steps=90)["actions"]
    second = run_episode(microwave_env, TASK, init_state_id=2, seed=3, max_steps=90)["actions"]
    other = run_episode(microwave_env, TASK, init_state_id=2, seed=4, max_steps=90)["actions"]
    np.testing.assert_array_equal(first, second)
    assert not np.array_equal(first, other)


def test_door_geometry_follows_the_microwave_pose():
    from rcnf_gym.experts.microwave import door_frame, hinge_xy

    info = {
        "object_poses": {"microwave_1": np.array([0.01, 0.35, 0.92, 0, 0, 0, 1.0])},
        "articulations": {"microwave_1_microjoint": -np.pi / 2},
    }
    np.testing.assert_allclose(hinge_xy(info), [0.01 - 0.1725, 0.35 - 0.088])
    along, out = door_frame(info, -np.pi / 2)  # wide open: the door points at the robot, face to -x
    np.testing.assert_allclose(along, [0, -1], atol=1e-12)
    np.testing.assert_allclose(out, [-1, 0], atol=1e-12)
    along, out = door_frame(info, 0.0)  # closed: along +x, outer face towards the robot (-y)
    np.testing.assert_allclose(out, [0, -1], atol=1e-12)


@pytest.mark.slow
def test_sweep_over_init_states_0_to_49():
    assert_sweep_succeeds(TASK, MAX_STEPS - IDLE_STEPS)

"""The microwave expert (task 9): the yellow-and-white mug into the microwave, then close the door."""

from __future__ import annotations

import numpy as np
import pytest

from rcnf_gym.experts import make_expert

TASK = 9
MAX_STEPS, IDLE_STEPS = 520, 10
EXPECTED_PHASES = [
    "approach", "grasp", "lift", "transport", "place", "release", "retreat", "approach", "push", "retreat", "done",
]  # fmt: skip


@pytest.fixture(scope="module")
def microwave_env():
    from rcnf_gym.envs.libero_env import LiberoEnv

    env = LiberoEnv(task=TASK, terminate_on_success=False)
    yield env
    env.close()


def run_episode(env, init_state: int, seed: int, max_steps: int = MAX_STEPS) -> dict:
    """Roll the expert out; success is LIBERO's predicate ``IDLE_STEPS`` steps after the expert is done."""
    expert = make_expert(TASK, seed=seed)
    obs, info = env.reset(seed=seed, options={"init_state_id": init_state})
    actions, phases, done_at = [], [], None
    for step in range(max_steps):
        action = expert(obs, info)
        actions.append(np.asarray(action).copy())
        phases.append((expert.phase, expert.current_object))
        obs, _, _, _, info = env.step(action)
        if expert.done and done_at is None:
            done_at = step + 1
        if done_at is not None and step + 1 >= done_at + IDLE_STEPS:
            break
    return {
        "success": bool(info["is_success"]) and done_at is not None,
        "length": done_at,
        "actions": np.array(actions),
        "phases": [p for k, p in enumerate(phases) if k == 0 or phases[k - 1] != p],
        "door": info["articulations"]["microwave_1_microjoint"],
    }


def test_puts_the_mug_in_and_closes_the_door(microwave_env):
    result = run_episode(microwave_env, init_state=0, seed=0)
    assert result["success"], f"LIBERO's predicate false after the retreat (door at {result['door']:.4f})"
    assert result["door"] > -0.005
    assert result["length"] < MAX_STEPS - IDLE_STEPS
    labels = [phase for phase, _ in result["phases"]]
    assert [p for k, p in enumerate(labels) if k == 0 or labels[k - 1] != p] == EXPECTED_PHASES
    assert ("grasp", "white_yellow_mug_1") in result["phases"] and ("push", "microwave_1") in result["phases"]


def test_same_seed_same_actions(microwave_env):
    first = run_episode(microwave_env, init_state=2, seed=3, max_steps=90)["actions"]
    second = run_episode(microwave_env, init_state=2, seed=3, max_steps=90)["actions"]
    other = run_episode(microwave_env, init_state=2, seed=4, max_steps=90)["actions"]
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
    from rcnf_gym.envs.libero_env import LiberoEnv

    env = LiberoEnv(task=TASK, terminate_on_success=False)
    try:
        results = {i: run_episode(env, init_state=i, seed=i) for i in range(50)}
    finally:
        env.close()
    failures = {i: round(r["door"], 4) for i, r in results.items() if not r["success"]}
    assert len(failures) <= 1, f"success {1 - len(failures) / 50:.0%}, failed init states (door q) {failures}"

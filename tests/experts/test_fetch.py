"""The Fetch expert solves pick-and-place by Fetch's own success check, on every kind of goal."""

import numpy as np

from rcnf_gym.envs.fetch_env import FetchPickPlaceEnv
from rcnf_gym.experts import make_expert


def run(env, expert, init_state_id, seed, steps=100):
    obs, info = env.reset(seed=seed, options={"init_state_id": init_state_id})
    expert.reset(seed)
    phases = []
    for _ in range(steps):
        obs, _, _, _, info = env.step(expert(obs, info))
        phases.append(expert.phase)
        if expert.done:
            break
    return info, phases


def test_expert_succeeds_by_fetchs_own_check_on_table_and_air_goals():
    env = FetchPickPlaceEnv(terminate_on_success=False)
    expert = make_expert(13)
    heights = []
    try:
        for k in range(10):
            info, phases = run(env, expert, k, seed=k)
            assert expert.done and info["is_success"], (k, phases[-5:])
            cube, goal = info["object_poses"]["object0"][:3], info["object_poses"]["target"][:3]
            assert np.linalg.norm(cube - goal) < env.fetch.distance_threshold
            assert phases.index("grasp") < phases.index("lift") < phases.index("transport")
            heights.append(goal[2] - env.fetch.height_offset)
    finally:
        env.close()
    assert min(heights) < 0.01 < max(heights)  # goals on the table and in the air were both solved


def test_same_seed_same_trajectory_and_seeds_vary_it():
    env = FetchPickPlaceEnv(terminate_on_success=False)
    try:
        a = make_expert(13, seed=4)
        b = make_expert(13, seed=4)
        c = make_expert(13, seed=5)
        assert a.params == b.params and a.params != c.params
        info_a, phases_a = run(env, a, 2, seed=4)
        info_b, phases_b = run(env, b, 2, seed=4)
        np.testing.assert_array_equal(info_a["object_poses"]["object0"], info_b["object_poses"]["object0"])
        assert phases_a == phases_b
    finally:
        env.close()

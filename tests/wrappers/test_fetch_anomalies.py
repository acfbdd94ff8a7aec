"""The anomalies on the second robot family, tested physically on Fetch pick-and-place.

Slippage: the cube really falls to the table; Gripper Open: it is never lifted; Misplace: it ends
on the table away from the goal and Fetch's success check is false. Model edits end with the episode.
"""

import gymnasium as gym
import numpy as np
import pytest

import rcnf_gym  # noqa: F401
from rcnf_gym.experts import make_expert


def rollout(anomaly, init_state_id, seed, steps=100, **kwargs):
    env = gym.make("FetchAnomaly-v0", anomaly=anomaly, terminate_on_success=False, **kwargs)
    obs, info = env.reset(seed=seed, options={"init_state_id": init_state_id})
    expert = make_expert(13, seed=seed)
    infos = [info]
    for _ in range(steps):
        obs, _, _, truncated, info = env.step(expert(obs, info))
        infos.append(info)
        if truncated:
            break
    return env, infos


def cube_z(infos):
    return np.array([i["object_poses"]["object0"][2] for i in infos])


@pytest.mark.parametrize("init_state_id", [0, 3, 6])
def test_slippage_drops_the_held_cube_to_the_table(init_state_id):
    env, infos = rollout("slippage", init_state_id, seed=init_state_id)
    try:
        t = infos[-1]["t_anomaly"]
        assert t > 0
        z, table = cube_z(infos), env.unwrapped.fetch.height_offset
        assert z[t - 1] > table + 0.03  # held and lifted when it starts
        assert abs(z[min(t + 15, len(z) - 1)] - table) < 0.005  # on the table 15 steps later
        assert np.all(np.abs(z) < 2.0)  # and the simulation stayed stable
        grip_closed = [i for i in infos[t:] if i["anomaly_label"] == 1]
        assert grip_closed and all(i["anomaly_active"] for i in grip_closed)
        model = env.unwrapped.model
        fingers, _ = env.unwrapped.finger_geoms()
        assert np.all(model.geom_friction[fingers] == 0.0)
        env.reset(seed=1, options={"init_state_id": 1})
        assert np.all(model.geom_friction[fingers] > 0.0) and env.unwrapped.snapshot.changed_fields() == []
    finally:
        env.close()


def test_gripper_open_never_lifts_the_cube():
    env, infos = rollout("gripper_open", 2, seed=2)
    try:
        assert infos[-1]["t_anomaly"] > 0
        assert cube_z(infos).max() < env.unwrapped.fetch.height_offset + 0.005
        assert not infos[-1]["is_success"]
    finally:
        env.close()


@pytest.mark.parametrize("init_state_id", [1, 4])
def test_misplace_sets_the_cube_down_away_from_the_goal(init_state_id):
    env, infos = rollout("misplace", init_state_id, seed=init_state_id)
    try:
        last = infos[-1]
        assert last["t_anomaly"] > 0 and not last["is_success"]
        cube, goal = last["object_poses"]["object0"][:3], last["object_poses"]["target"][:3]
        assert np.linalg.norm(cube[:2] - goal[:2]) > 0.1
        assert abs(cube[2] - env.unwrapped.fetch.height_offset) < 0.005  # resting on the table
        assert env.get_wrapper_attr("anomaly_params")()["distance"] >= 0.12
    finally:
        env.close()


def test_misplace_rejects_bad_arguments():
    from rcnf_gym.wrappers import Misplace

    with pytest.raises(ValueError, match="distance"):
        Misplace(distance=(0.2, 0.1))
    with pytest.raises(ValueError, match="workspace"):
        Misplace(workspace=(1.5, 0.4, 1.1, 1.0))

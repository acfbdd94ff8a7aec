"""The anomalies really happen in the physics of the real book scene, under the real book expert."""

import numpy as np
import pytest

from rcnf_gym.anomalies import Slippage
from rcnf_gym.experts import make_expert
from rcnf_gym.wrappers import AnomalyInjectionWrapper

SEED, INIT = 0, 41


def run(env, seed=SEED, init_state_id=INIT, steps=520):
    """Roll the book expert; returns per-frame book height, labels, and the last info."""
    expert = make_expert(5, seed=seed)
    obs, info = env.reset(seed=seed, options={"init_state_id": init_state_id})
    z, labels = [info["object_poses"]["black_book_1"][2]], [info.get("anomaly_label", 0)]
    for _ in range(steps):
        obs, _, _, _, info = env.step(expert(obs, info))
        z.append(info["object_poses"]["black_book_1"][2])
        labels.append(info.get("anomaly_label", 0))
        if expert.done:
            break
    return np.array(z), np.array(labels), info


def test_slippage_drops_the_held_book_which_stays_held_without_it(book_env):
    z_normal, _, _ = run(book_env)
    env = AnomalyInjectionWrapper(book_env, "slippage", delay=(15, 15))  # well into the lift
    z, labels, info = run(env)
    t = info["t_anomaly"]
    assert t > 0 and labels[:t].sum() == 0 and labels[t:].all()
    assert z[t] - z[0] > 0.05  # it was lifted when the anomaly started
    assert z[t] - z[t + 15] > 0.05  # and falls by several centimetres within a few steps
    assert z_normal[t + 15] - z_normal[t] > -0.01  # the same seed without the anomaly keeps it
    assert not info["is_success"]


def test_gripper_open_never_lifts_the_book(book_env):
    env = AnomalyInjectionWrapper(book_env, "gripper_open")
    z, labels, info = run(env)
    assert info["t_anomaly"] > 0 and labels[-1] == 1
    assert z.max() - z[0] < 0.01
    assert not info["is_success"]


def test_reset_after_an_anomaly_gives_the_unmodified_model_back(book_env):
    friction, priority = book_env.model.geom_friction.copy(), book_env.model.geom_priority.copy()
    env = AnomalyInjectionWrapper(book_env, "slippage", delay=(0, 0))
    _, _, info = run(env)
    assert info["t_anomaly"] > 0 and not np.array_equal(book_env.model.geom_friction, friction)
    env.reset(seed=1)
    np.testing.assert_array_equal(book_env.model.geom_friction, friction)
    np.testing.assert_array_equal(book_env.model.geom_priority, priority)
    assert book_env.snapshot.changed_fields() == []


def test_transient_slippage_knocks_the_book_out_once_and_a_restart_regrasps_it(book_env):
    """Slippage(duration=k): the book falls, the fingers' friction is back after k steps, a re-plan succeeds."""
    friction, priority = book_env.model.geom_friction.copy(), book_env.model.geom_priority.copy()
    env = AnomalyInjectionWrapper(book_env, Slippage(delay=(0, 0), duration=10))
    expert = make_expert(5, seed=SEED)
    obs, info = env.reset(seed=SEED, options={"init_state_id": INIT})
    z, active, restarted = [], [], None
    for t in range(1, 521):
        obs, _, _, _, info = env.step(expert(obs, info))
        z.append(info["object_poses"]["black_book_1"][2])
        active.append(env.anomaly.active)
        if info["t_anomaly"] > 0 and t == info["t_anomaly"] + 12:  # friction back since 2 steps
            np.testing.assert_array_equal(book_env.model.geom_friction, friction)
            np.testing.assert_array_equal(book_env.model.geom_priority, priority)
            assert not env.anomaly.active and not info["anomaly_active"] and info["anomaly_label"] == 1
        if info["t_anomaly"] > 0 and t == info["t_anomaly"] + 20:
            restarted = t
            expert.restart(obs, info)  # what StateRollbackWrapper's handback lets a policy do
        if expert.done:
            break
    t_anomaly = info["t_anomaly"]
    assert t_anomaly > 0 and restarted is not None
    z = np.array(z)
    assert z[t_anomaly - 2] - z[t_anomaly + 18] > 0.02  # it fell back onto the table
    assert active[t_anomaly] and not active[t_anomaly + 11]
    assert info["is_success"]  # the re-planned expert grasped it again and put it in
    env.reset(seed=1)
    assert book_env.snapshot.changed_fields() == []


def test_slippage_duration_is_validated():
    with pytest.raises(ValueError, match="duration=0"):
        Slippage(duration=0)
    with pytest.raises(ValueError, match="duration=2.5"):
        Slippage(duration=2.5)
    assert Slippage().params().get("duration") is None and Slippage(duration=3).params()["duration"] == 3

"""The anomalies really happen in the physics of the real book scene, under the real book expert."""

import numpy as np
import pytest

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


@pytest.mark.parametrize(
    "compartment",
    ["left", pytest.param("front", marks=pytest.mark.slow), pytest.param("right", marks=pytest.mark.slow)],
)
def test_spatial_misalignment_puts_the_book_in_the_wrong_compartment(book_env, compartment):
    env = AnomalyInjectionWrapper(book_env, "spatial_misalignment", compartment=compartment)
    run(env)
    base = book_env
    assert base.eval_predicate("in", "black_book_1", f"desk_caddy_1_{compartment}_contain_region")
    assert not base.eval_predicate("in", "black_book_1", "desk_caddy_1_back_contain_region")


def test_reset_after_an_anomaly_gives_the_unmodified_model_back(book_env):
    friction, priority = book_env.model.geom_friction.copy(), book_env.model.geom_priority.copy()
    env = AnomalyInjectionWrapper(book_env, "slippage", delay=(0, 0))
    _, _, info = run(env)
    assert info["t_anomaly"] > 0 and not np.array_equal(book_env.model.geom_friction, friction)
    env.reset(seed=1)
    np.testing.assert_array_equal(book_env.model.geom_friction, friction)
    np.testing.assert_array_equal(book_env.model.geom_priority, priority)
    assert book_env.snapshot.changed_fields() == []

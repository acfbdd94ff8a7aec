"""Spatial Misalignment puts the book into the wrong compartment, by LIBERO's own ``In``, under the book expert.

Each episode is the real task-5 scene rolled out by the real task-5 expert (about 300 steps, 3-4 s);
the sweep over the test init states (40-49) x the three compartments x 3 seeds is ``slow``.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from rcnf_gym.anomalies import COMPARTMENTS, SpatialMisalignment
from rcnf_gym.experts import make_expert
from rcnf_gym.wrappers import AnomalyInjectionWrapper

BOOK = "black_book_1"
HORIZON = 520
TEST_INIT_STATES = range(40, 50)
SEEDS = (0, 1, 2)
MIN_RATE = 0.95


def roll(env, compartment: str | None, init_state_id: int, seed: int) -> dict:
    """One episode under the task-5 expert until the wrapper ends it; what the tests check."""
    wrapped = AnomalyInjectionWrapper(env, "spatial_misalignment", compartment=compartment)
    expert = make_expert(5, seed=seed)
    obs, info = wrapped.reset(seed=seed, options={"init_state_id": init_state_id})
    t_release, terminated, truncated = -1, False, False
    for t in range(1, HORIZON + 1):
        obs, _, terminated, truncated, info = wrapped.step(expert(obs, info))
        if t_release < 0 and wrapped.anomaly.phase == "release":
            t_release = t
        if terminated or truncated:
            break
    return {
        "steps": t,
        "t_release": t_release,
        "t_anomaly": info["t_anomaly"],
        "label": info["anomaly_label"],
        "terminated": terminated,
        "truncated": truncated,
        "finished": wrapped.anomaly.finished,
        "outcome": wrapped.anomaly_outcome(),
        "params": wrapped.anomaly_params(),
    }


@pytest.mark.parametrize(
    ("compartment", "init_state_id", "seed"), [("left", 41, 0), ("front", 44, 1), ("right", 47, 2)]
)
def test_the_book_ends_in_the_wrong_compartment_and_the_episode_ends_after_the_release(
    book_env, compartment, init_state_id, seed
):
    ep = roll(book_env, compartment, init_state_id, seed)
    assert ep["outcome"] == {"verified": True, "compartment": compartment, "in_wrong": True, "in_back": False}
    assert book_env.eval_predicate("in", BOOK, f"desk_caddy_1_{compartment}_contain_region")
    assert not book_env.eval_predicate("in", BOOK, "desk_caddy_1_back_contain_region")
    assert 0 < ep["t_anomaly"] < ep["t_release"] and ep["label"] == 1
    # truncated by the wrapper once the hand has retreated and the book settled, not at the horizon
    assert ep["truncated"] and ep["finished"] and not ep["terminated"]
    assert ep["steps"] - ep["t_release"] <= 120 and ep["steps"] <= 400, ep
    assert ep["params"]["compartment"] == compartment


def test_the_compartment_and_the_expert_seed_are_drawn_from_np_random(book_env):
    def draw(seed: int) -> tuple:
        anomaly = SpatialMisalignment()
        anomaly.reset(book_env, np.random.default_rng(seed))
        return anomaly.compartment, anomaly.params()["expert_seed"], anomaly.outcome(book_env)

    draws = [draw(seed) for seed in range(12)]
    assert draws == [draw(seed) for seed in range(12)]
    assert {c for c, _, _ in draws} == set(COMPARTMENTS)
    assert all(out == {"verified": None} for _, _, out in draws)  # never started


def test_an_unknown_compartment_is_refused():
    with pytest.raises(ValueError, match="compartment='back'"):
        SpatialMisalignment(compartment="back")
    with pytest.raises(ValueError, match="settle_steps=-1"):
        SpatialMisalignment(settle_steps=-1)


@pytest.mark.slow
def test_the_book_lands_in_the_wrong_compartment_in_95_percent_of_test_episodes(book_env):
    start, failures, episodes = time.perf_counter(), [], 0
    for compartment in COMPARTMENTS:
        for init_state_id in TEST_INIT_STATES:
            for seed in SEEDS:
                ep = roll(book_env, compartment, init_state_id, seed)
                episodes += 1
                if not ep["outcome"]["verified"]:
                    failures.append((compartment, init_state_id, seed, ep["outcome"]))
    rate = 1 - len(failures) / episodes
    print(
        f"\nspatial misalignment verified in {episodes - len(failures)}/{episodes} episodes "
        f"({rate:.1%}) in {time.perf_counter() - start:.0f} s; failures: {failures}"
    )
    assert rate >= MIN_RATE, failures

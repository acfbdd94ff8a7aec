"""The drawer expert (task 3): the black bowl into the bottom drawer, then the drawer closed.

The default tests run one real LIBERO episode (scene build ~7-10 s, episode ~10-20 s); the full
sweep over the 50 init states is ``slow``.
"""

from __future__ import annotations

import numpy as np
import pytest
from expert_rollouts import assert_sweep_succeeds, collapse, first_and_prefix

from rcnf_gym.experts import make_expert
from rcnf_gym.experts.base import PHASES

TASK = 3
MAX_EXPERT_STEPS = 480
PREFIX = 150
EXPECTED_PHASES = [
    "approach",
    "grasp",
    "lift",
    "transport",
    "place",
    "release",
    "retreat",
    "approach",
    "push",
    "retreat",
]


@pytest.fixture(scope="module")
def episode():
    return first_and_prefix(TASK, PREFIX)


def test_expert_solves_the_task_and_ends_in_time(episode):
    ep, _ = episode
    assert ep["done"] and ep["steps"] <= MAX_EXPERT_STEPS, ep["steps"]
    assert ep["success"], "LIBERO's success false after release, push, retreat and idling"
    assert (
        ep["info"]["articulations"]["white_cabinet_1_bottom_level"] > 0.0
    )  # LIBERO's Close needs the joint strictly above 0


def test_phases_follow_the_plan(episode):
    ep, _ = episode
    assert set(ep["phases"]) <= set(PHASES)
    assert collapse(ep["phases"]) == EXPECTED_PHASES
    by_phase = {ph: {o for o, p in zip(ep["objects"], ep["phases"], strict=True) if p == ph} for ph in PHASES}
    assert by_phase["grasp"] == {"akita_black_bowl_1"}
    assert by_phase["push"] == {"white_cabinet_1_bottom_drawer"}


def test_same_seed_gives_the_same_actions(episode):
    ep, again = episode
    assert len(again["actions"]) == PREFIX
    np.testing.assert_array_equal(again["actions"], ep["actions"][:PREFIX])


def test_params_are_seeded():
    a, b, c = make_expert(TASK, seed=3), make_expert(TASK, seed=3), make_expert(TASK, seed=4)
    assert a.params == b.params and a.params != c.params


@pytest.mark.slow
def test_success_rate_over_all_init_states():
    assert_sweep_succeeds(TASK, MAX_EXPERT_STEPS)

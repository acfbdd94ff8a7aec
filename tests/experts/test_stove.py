"""The stove experts: task 2 (knob on, moka pot on the burner) and task 8 (both moka pots on it).

Each default test runs one real LIBERO episode per task (scene build ~7-10 s, episode ~10-20 s);
the full sweep over the 50 init states is ``slow``.
"""

from __future__ import annotations

import numpy as np
import pytest
from expert_rollouts import assert_sweep_succeeds, collapse, first_and_prefix

from rcnf_gym.experts import make_expert
from rcnf_gym.experts.base import PHASES

MAX_EXPERT_STEPS = 480  # an expert must be done well inside the 520-step horizon
PREFIX = 150  # steps re-run for the same-seed check

POT_PHASES = ["approach", "grasp", "lift", "transport", "place", "release", "retreat"]
EXPECTED_PHASES = {
    2: ["approach", "grasp", "turn", "release", "retreat", *POT_PHASES],
    8: POT_PHASES + POT_PHASES,
}


@pytest.fixture(scope="module", params=[2, 8])
def episode(request):
    """One default-seed episode of the task plus a same-seed re-run of its first steps."""
    return (request.param, *first_and_prefix(request.param, PREFIX))


def test_expert_solves_the_task_and_ends_in_time(episode):
    task, ep, _ = episode
    assert ep["done"] and ep["steps"] <= MAX_EXPERT_STEPS, ep["steps"]
    assert ep["success"], f"task {task}: LIBERO's success false after release, retreat and idling"
    assert ep["info"]["articulations"]["flat_stove_1_button"] >= 0.5  # TurnOn (task 8 starts on)


def test_phases_follow_the_plan(episode):
    task, ep, _ = episode
    assert set(ep["phases"]) <= set(PHASES)
    assert collapse(ep["phases"]) == EXPECTED_PHASES[task]
    grasped = collapse([o for o, ph in zip(ep["objects"], ep["phases"], strict=True) if ph == "grasp"])
    assert grasped == (["flat_stove_1", "moka_pot_1"] if task == 2 else ["moka_pot_2", "moka_pot_1"])


def test_same_seed_gives_the_same_actions(episode):
    _, ep, again = episode
    assert len(again["actions"]) == PREFIX
    np.testing.assert_array_equal(again["actions"], ep["actions"][:PREFIX])


@pytest.mark.parametrize("task", [2, 8])
def test_params_are_seeded(task):
    a, b, c = make_expert(task, seed=3), make_expert(task, seed=3), make_expert(task, seed=4)
    assert a.params == b.params and a.params != c.params
    a.reset(4)
    assert a.params == c.params


@pytest.mark.slow
@pytest.mark.parametrize("task", [2, 8])
def test_success_rate_over_all_init_states(task):
    assert_sweep_succeeds(task, MAX_EXPERT_STEPS)

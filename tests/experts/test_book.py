"""The book expert: task 5 (back compartment) and its LIBERO-90 variants (left, front, right).

The default tests run real LIBERO episodes (a scene build ~7-14 s, an episode ~3-8 s each); the
sweeps over the 50 init states are ``slow``.
"""

from __future__ import annotations

import numpy as np
import pytest
from expert_rollouts import assert_sweep_succeeds, collapse, first_and_prefix

from rcnf_gym.envs.tasks import ALL_TASKS
from rcnf_gym.experts import make_expert
from rcnf_gym.experts.base import PHASES

TASKS = (5, 10, 11, 12)  # back, left, front, right
MAX_EXPERT_STEPS = 400
PREFIX = 120
EXPECTED_PHASES = ["approach", "grasp", "lift", "transport", "place", "release", "retreat"]


@pytest.fixture(scope="module", params=TASKS, ids=[f"task{t}" for t in TASKS])
def episode(request):
    return (request.param, *first_and_prefix(request.param, PREFIX))


def test_expert_solves_the_task_and_ends_in_time(episode):
    task, ep, _ = episode
    assert ep["done"] and ep["steps"] <= MAX_EXPERT_STEPS, ep["steps"]
    assert ep["success"], f"task {task}: LIBERO's success false after release, retreat and idling"


def test_phases_follow_the_plan(episode):
    _, ep, _ = episode
    assert set(ep["phases"]) <= set(PHASES)
    assert collapse(ep["phases"]) == EXPECTED_PHASES
    handled = {
        o for o, p in zip(ep["objects"], ep["phases"], strict=True) if p in ("grasp", "transport", "place")
    }
    assert handled == {"black_book_1"}


def test_same_seed_gives_the_same_actions(episode):
    _, ep, again = episode
    assert len(again["actions"]) == PREFIX
    np.testing.assert_array_equal(again["actions"], ep["actions"][:PREFIX])


def test_params_are_seeded_and_the_variants_resolve():
    a, b, c = make_expert(5, seed=3), make_expert(5, seed=3), make_expert(5, seed=4)
    assert a.params == b.params and a.params != c.params
    for task in TASKS[1:]:
        assert make_expert(ALL_TASKS[task].prompt).task.index == task
    with pytest.raises(ValueError):
        from rcnf_gym.experts.book import BookExpert

        BookExpert(0)


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS, ids=[f"task{t}" for t in TASKS])
def test_success_rate_over_all_init_states(task):
    assert_sweep_succeeds(task, MAX_EXPERT_STEPS)

"""The drawer expert (task 3): the black bowl into the bottom drawer, then the drawer closed.

The default tests run one real LIBERO episode (scene build ~7-10 s, episode ~10-20 s); the full
sweep over the 50 init states is ``slow``.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from rcnf_gym.experts import make_expert
from rcnf_gym.experts.base import PHASES

TASK = 3
IDLE_STEPS = 10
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


def run_episode(env, init_state_id: int, seed: int, max_steps: int | None = None) -> dict:
    """Run the expert to its end (or ``max_steps``), then idle; what the tests check."""
    obs, info = env.reset(seed=seed, options={"init_state_id": init_state_id})
    expert = make_expert(TASK, seed=seed)
    actions, phases, objects = [], [], []
    limit = env.horizon if max_steps is None else max_steps
    while len(actions) < limit:
        action = expert(obs, info)
        if expert.done:
            break
        actions.append(action)
        phases.append(expert.phase)
        objects.append(expert.current_object)
        obs, _, _, _, info = env.step(action)
    steps = len(actions)
    if max_steps is None:
        for _ in range(IDLE_STEPS):
            obs, _, _, _, info = env.step(expert(obs, info))
    return {
        "success": bool(info["is_success"]),
        "steps": steps,
        "done": expert.done,
        "actions": np.array(actions),
        "phases": phases,
        "objects": objects,
        "drawer_q": info["articulations"]["white_cabinet_1_bottom_level"],
    }


@pytest.fixture(scope="module")
def episode():
    from rcnf_gym.envs.libero_env import LiberoEnv

    env = LiberoEnv(task=TASK, terminate_on_success=False)
    try:
        full = run_episode(env, init_state_id=0, seed=0)
        again = run_episode(env, init_state_id=0, seed=0, max_steps=PREFIX)
    finally:
        env.close()
    return full, again


def test_expert_solves_the_task_and_ends_in_time(episode):
    ep, _ = episode
    assert ep["done"] and ep["steps"] <= MAX_EXPERT_STEPS, ep["steps"]
    assert ep["success"], "LIBERO's success false after release, push, retreat and idling"
    assert ep["drawer_q"] > 0.0  # LIBERO's Close needs the joint strictly above 0


def test_phases_follow_the_plan(episode):
    ep, _ = episode
    assert set(ep["phases"]) <= set(PHASES)
    assert [k for k, _ in itertools.groupby(ep["phases"])] == EXPECTED_PHASES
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
    from rcnf_gym.envs.libero_env import LiberoEnv

    env = LiberoEnv(task=TASK, terminate_on_success=False)
    try:
        results = {i: run_episode(env, init_state_id=i, seed=i) for i in range(50)}
    finally:
        env.close()
    failed = {i: r["steps"] for i, r in results.items() if not (r["success"] and r["done"])}
    assert len(failed) <= 1, f"failed init states (steps) {failed}"
    assert max(r["steps"] for r in results.values()) <= MAX_EXPERT_STEPS

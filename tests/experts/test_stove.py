"""The stove experts: task 2 (knob on, moka pot on the burner) and task 8 (both moka pots on it).

Each default test runs one real LIBERO episode per task (scene build ~7-10 s, episode ~10-20 s);
the full sweep over the 50 init states is ``slow``.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from rcnf_gym.experts import make_expert
from rcnf_gym.experts.base import PHASES

IDLE_STEPS = 10  # steps after the expert is done, before success is read
MAX_EXPERT_STEPS = 480  # an expert must be done well inside the 520-step horizon
PREFIX = 150  # steps re-run for the same-seed check

POT_PHASES = ["approach", "grasp", "lift", "transport", "place", "release", "retreat"]
EXPECTED_PHASES = {
    2: ["approach", "grasp", "turn", "release", "retreat", *POT_PHASES],
    8: POT_PHASES + POT_PHASES,
}


def run_episode(env, task: int, init_state_id: int, seed: int, max_steps: int | None = None) -> dict:
    """Run the expert to its end (or ``max_steps``), then idle; what the tests check."""
    obs, info = env.reset(seed=seed, options={"init_state_id": init_state_id})
    expert = make_expert(task, seed=seed)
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
        "articulations": info["articulations"],
    }


def collapse(labels: list) -> list:
    return [k for k, _ in itertools.groupby(labels)]


@pytest.fixture(scope="module", params=[2, 8])
def episode(request):
    """One default-seed episode of the task plus a same-seed re-run of its first steps."""
    from rcnf_gym.envs.libero_env import LiberoEnv

    task = request.param
    env = LiberoEnv(task=task, terminate_on_success=False)
    try:
        full = run_episode(env, task, init_state_id=0, seed=0)
        again = run_episode(env, task, init_state_id=0, seed=0, max_steps=PREFIX)
    finally:
        env.close()
    return task, full, again


def test_expert_solves_the_task_and_ends_in_time(episode):
    task, ep, _ = episode
    assert ep["done"] and ep["steps"] <= MAX_EXPERT_STEPS, ep["steps"]
    assert ep["success"], f"task {task}: LIBERO's success false after release, retreat and idling"
    assert ep["articulations"]["flat_stove_1_button"] >= 0.5  # TurnOn (task 8 starts on)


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
    from rcnf_gym.envs.libero_env import LiberoEnv

    env = LiberoEnv(task=task, terminate_on_success=False)
    try:
        results = {i: run_episode(env, task, init_state_id=i, seed=i) for i in range(50)}
    finally:
        env.close()
    failed = {i: r["steps"] for i, r in results.items() if not (r["success"] and r["done"])}
    assert len(failed) <= 1, f"task {task}: failed init states (steps) {failed}"
    assert max(r["steps"] for r in results.values()) <= MAX_EXPERT_STEPS

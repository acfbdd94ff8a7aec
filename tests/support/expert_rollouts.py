"""What every expert test needs: one rollout loop, a scene per task, and the 50-init-state sweep.

On the test path through ``pythonpath`` in ``pyproject.toml``: ``from expert_rollouts import ...``.
"""

from __future__ import annotations

import itertools

import numpy as np

from rcnf_gym.envs.tasks import task_by_index
from rcnf_gym.experts import make_expert

IDLE_STEPS = 10  # steps after the expert is done, before LIBERO's success is read


def make_task_env(task: int):
    """A real LIBERO scene for ``task`` (any index of ``task_by_index``: the book variants, the suites)
    that keeps running after success."""
    from rcnf_gym.envs.libero_env import LiberoEnv

    return LiberoEnv(task=task_by_index(task).name, terminate_on_success=False)


def run_episode(env, task: int, init_state_id: int, seed: int, max_steps: int | None = None) -> dict:
    """Run the expert until it is done (or ``max_steps``); a full run then idles and reads success.

    Returns the per-step ``actions``, ``phases`` and ``objects`` of the expert's own steps, how many
    there were (``steps``), whether it finished (``done``), the last ``info``, and ``success``: LIBERO's
    predicate after the idle steps, for an expert that finished.
    """
    obs, info = env.reset(seed=seed, options={"init_state_id": init_state_id})
    expert = make_expert(task_by_index(task).name, seed=seed)
    actions, phases, objects = [], [], []
    limit = task_by_index(task).max_steps if max_steps is None else max_steps
    while len(actions) < limit:
        action = expert(obs, info)
        if expert.done:
            break
        actions.append(np.asarray(action, dtype=np.float64).copy())
        phases.append(expert.phase)
        objects.append(expert.current_object)
        obs, _, _, _, info = env.step(action)
    if max_steps is None:
        for _ in range(IDLE_STEPS):
            obs, _, _, _, info = env.step(expert(obs, info))
    return {
        "success": bool(info["is_success"]) and expert.done,
        "steps": len(actions),
        "done": expert.done,
        "actions": np.array(actions),
        "phases": phases,
        "objects": objects,
        "info": info,
    }


def collapse(labels: list) -> list:
    """Consecutive repeats merged: the sequence of phases (or objects) an episode went through."""
    return [k for k, _ in itertools.groupby(labels)]


def sweep(task: int, init_states: range = range(50)) -> dict[int, dict]:
    """One full episode per init state (seed = init state id) on one scene."""
    env = make_task_env(task)
    try:
        return {i: run_episode(env, task, init_state_id=i, seed=i) for i in init_states}
    finally:
        env.close()


def assert_sweep_succeeds(task: int, max_expert_steps: int, allowed_failures: int = 1) -> None:
    """At least 49 of 50 init states solved (98%), every expert done inside ``max_expert_steps``."""
    results = sweep(task)
    failed = {i: r["steps"] for i, r in results.items() if not r["success"]}
    assert len(failed) <= allowed_failures, f"task {task}: failed init states (expert steps) {failed}"
    assert max(r["steps"] for r in results.values()) <= max_expert_steps


def first_and_prefix(task: int, prefix: int) -> tuple[dict, dict]:
    """A full episode from init state 0 (seed 0) and a same-seed re-run of its first ``prefix`` steps."""
    env = make_task_env(task)
    try:
        return run_episode(env, task, 0, 0), run_episode(env, task, 0, 0, max_steps=prefix)
    finally:
        env.close()

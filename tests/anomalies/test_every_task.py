"""Each extended family on every LIBERO-10 task where it applies, under the real expert: verified."""

import pytest

from rcnf_gym.anomalies import anomaly_class
from rcnf_gym.data.benchmark import EXTENDED_ANOMALIES
from rcnf_gym.envs.tasks import task_by_index
from rcnf_gym.experts import make_expert
from rcnf_gym.wrappers import AnomalyInjectionWrapper

INIT_STATES = (40, 41)


def rollout(env, task: int, seed: int, init_state_id: int) -> dict:
    expert = make_expert(task, seed=seed)
    obs, info = env.reset(seed=seed, options={"init_state_id": init_state_id})
    for _ in range(task_by_index(task).max_steps):
        obs, _, terminated, truncated, info = env.step(expert(obs, info))
        if terminated or truncated or expert.done:
            break
    return {"t_anomaly": info["t_anomaly"], **env.anomaly_outcome()}


@pytest.mark.slow
@pytest.mark.parametrize("task", range(10))
def test_every_family_that_applies_happens_on_the_task(task):
    from rcnf_gym.envs.libero_env import LiberoEnv

    families = [a for a in EXTENDED_ANOMALIES if anomaly_class(a).applies_to(task_by_index(task))]
    base = LiberoEnv(task=task_by_index(task).name)
    results = {}
    try:
        for name in families:
            env = AnomalyInjectionWrapper(base, name)
            for init in INIT_STATES:
                results[(name, init)] = rollout(env, task, 7_000 + init, init)
            env.anomaly.undo(base)  # what the wrapper's close does, without closing the shared scene
    finally:
        base.close()
    print(f"\ntask {task}: " + ", ".join(f"{n}@{i}: {r}" for (n, i), r in results.items()))
    failed = {k: r for k, r in results.items() if r["t_anomaly"] < 0 or r["verified"] is not True}
    assert not failed, failed

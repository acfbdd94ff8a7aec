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
def test_every_family_happens_on_every_task_where_it_applies():
    """Two episodes of each family on each task; per family at least 90% verified (the benchmark
    leaves the others out), and every family triggered on every task."""
    from rcnf_gym.envs.libero_env import LiberoEnv

    results = {}
    for task in range(10):
        families = [a for a in EXTENDED_ANOMALIES if anomaly_class(a).applies_to(task_by_index(task))]
        base = LiberoEnv(task=task_by_index(task).name)
        try:
            for name in families:
                env = AnomalyInjectionWrapper(base, name)
                for init in INIT_STATES:
                    results[(name, task, init)] = rollout(env, task, 7_000 + init, init)
                env.anomaly.undo(base)  # what the wrapper's close does, without closing the scene
        finally:
            base.close()
    for name in EXTENDED_ANOMALIES:
        mine = {k: r for k, r in results.items() if k[0] == name}
        verified = sum(r["verified"] is True for r in mine.values())
        print(
            f"\n{name}: {verified}/{len(mine)} verified; not: "
            f"{ {k[1:]: r for k, r in mine.items() if r['verified'] is not True} }"
        )
        assert all(r["t_anomaly"] >= 0 for r in mine.values()), name
        assert verified >= 0.9 * len(mine), (name, mine)

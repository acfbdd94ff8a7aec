"""Push really knocks the held object out of the grip in the real scenes, and it stays on the table."""

from __future__ import annotations

import time

import numpy as np
import pytest

from rcnf_gym.anomalies.push import Push, object_body
from rcnf_gym.envs.tasks import FETCH_TASK_INDEX, INDEXED_TASKS
from rcnf_gym.experts import make_expert
from rcnf_gym.wrappers import AnomalyInjectionWrapper

SEED, INIT = 0, 41


def run(env, task: int, seed: int, init_state_id: int, horizon: int = 520, after: int = 40) -> dict:
    """Roll the task's expert to its end, at least ``after`` steps past ``t_anomaly``; per-frame object
    poses, labels, whether the push is on, and the force it applied."""
    t0 = time.perf_counter()
    expert = make_expert(task, seed=seed)
    obs, info = env.reset(seed=seed, options={"init_state_id": init_state_id})
    push, data = env.anomaly, env.unwrapped.mj_data
    z, labels, active, forces = [], [info["anomaly_label"]], [info["anomaly_active"]], []
    for _ in range(horizon):
        obs, _, _, truncated, info = env.step(expert(obs, info))
        labels.append(info["anomaly_label"])
        active.append(info["anomaly_active"])
        if push.target is not None:
            z.append(info["object_poses"][push.target][2])
        forces.append(float(np.linalg.norm(data.xfrc_applied[:, :3], axis=1).max()))
        t = info["t_anomaly"]
        if truncated or (expert.done and t > 0 and len(labels) > t + after):
            break
    return {
        "labels": np.array(labels),
        "active": np.array(active),
        "forces": np.array(forces),
        "info": info,
        "wall_s": time.perf_counter() - t0,
    }


def check_push(env, rollout: dict) -> dict:
    """The push's facts, measured again from the frames; returns the outcome."""
    outcome = env.anomaly_outcome()
    t, info = rollout["info"]["t_anomaly"], rollout["info"]
    assert t > 0 and rollout["labels"][:t].sum() == 0 and rollout["labels"][t:].all()
    released = outcome["steps_to_release"]
    assert released is not None and released <= 20, outcome
    end = t + released + env.anomaly.confirm - 2  # the first frame after the push was cleared for good
    assert rollout["active"][t:end].all() and not rollout["active"][end:].any()
    forces = rollout["forces"]  # forces[j - 1]: the force left applied at frame j
    assert forces[t - 1] > 0 and forces[end - 1 :].max() == 0.0  # on while it pushed, then off
    rest_z = env.anomaly.tracker.rest_z[env.anomaly.target]
    assert info["object_poses"][env.anomaly.target][2] > rest_z - 0.05  # still on the table or its support
    assert outcome["verified"] is True, outcome
    return outcome


def test_push_arguments_are_validated():
    with pytest.raises(ValueError, match="force=\\(5, 1\\)"):
        Push(force=(5, 1))
    with pytest.raises(ValueError, match="growth=0.5"):
        Push(growth=0.5)
    with pytest.raises(ValueError, match="down=1.5"):
        Push(down=1.5)
    with pytest.raises(ValueError, match="speed=0"):
        Push(speed=0)
    with pytest.raises(ValueError, match="confirm=0"):
        Push(confirm=0)
    with pytest.raises(ValueError, match="max_steps=2.5"):
        Push(max_steps=2.5)
    assert all(Push.applies_to(t) for t in INDEXED_TASKS)


def test_push_knocks_the_book_out_of_the_grip_onto_the_table_and_reset_undoes_it(book_env):
    model, data = book_env.mj_model, book_env.mj_data
    env = AnomalyInjectionWrapper(book_env, Push())
    rollout = run(env, 5, SEED, INIT)
    outcome = check_push(env, rollout)
    assert not rollout["info"]["is_success"]  # the book never reached the caddy
    assert 10.0 <= outcome["peak_force_n"] <= 200.0  # a 43 g book comes free at tens of newtons
    body = object_body(book_env, "black_book_1")
    assert body == book_env.pose_bodies["black_book_1"]
    dof = int(model.body_dofadr[body])
    env.reset(seed=1)
    assert not data.xfrc_applied.any() and not data.qfrc_applied.any()
    assert book_env.snapshot.changed_fields() == []  # the speed limit's damping is back to the model's own
    assert model.dof_damping[dof] == pytest.approx(0.0005)


def test_the_push_persists_over_the_substeps_of_a_step_and_undo_clears_it(book_env):
    """xfrc_applied is state: robosuite's substeps do not clear it, only the anomaly does."""
    env = AnomalyInjectionWrapper(book_env, Push(delay=(0, 0)))
    expert = make_expert(5, seed=SEED)
    obs, info = env.reset(seed=SEED, options={"init_state_id": INIT})
    model, data = book_env.mj_model, book_env.mj_data
    for _ in range(300):
        obs, _, _, _, info = env.step(expert(obs, info))
        if info["t_anomaly"] > 0:
            break
    assert env.anomaly.active
    body = object_body(book_env, env.anomaly.target)
    dofs = slice(int(model.body_dofadr[body]), int(model.body_dofadr[body]) + 3)
    pushed = data.xfrc_applied[body].copy()
    assert np.linalg.norm(pushed[:3]) >= 10.0
    obs, _, _, _, info = book_env.step(expert(obs, info))  # the env alone: 25 MuJoCo substeps, no hook
    np.testing.assert_array_equal(data.xfrc_applied[body], pushed)
    saved_damping = env.anomaly.saved["damping"].copy()
    assert (model.dof_damping[dofs] > saved_damping).all()  # the speed limit is on
    env.anomaly.undo(book_env)
    assert not data.xfrc_applied.any() and not data.qfrc_applied.any() and not env.anomaly.active
    np.testing.assert_array_equal(model.dof_damping[dofs], saved_damping)
    env.reset(seed=1)
    assert book_env.snapshot.changed_fields() == []


def sweep(env, task: int, inits: list[int], horizon: int = 520) -> dict:
    results = {}
    for init in inits:
        rollout = run(env, task, init, init, horizon=horizon)
        outcome = env.anomaly_outcome()
        try:
            check_push(env, rollout)
            ok = True
        except AssertionError:
            ok = False
        results[init] = {"ok": ok, **outcome, "wall_s": round(rollout["wall_s"], 1)}
    print(f"push task {task}: {results}")
    return results


@pytest.mark.slow
def test_push_sweep_on_the_book_test_init_states(book_env):
    results = sweep(AnomalyInjectionWrapper(book_env, Push()), 5, list(range(40, 50)))
    assert sum(r["ok"] for r in results.values()) >= 9, results


@pytest.mark.slow
@pytest.mark.parametrize("task", [0, 6])
def test_push_sweep_on_libero_tasks(task):
    from rcnf_gym.envs.libero_env import LiberoEnv

    base = LiberoEnv(task=task, terminate_on_success=False)
    try:
        results = sweep(AnomalyInjectionWrapper(base, Push()), task, [40, 41, 42, 43])
    finally:
        base.close()
    assert sum(r["ok"] for r in results.values()) >= 3, results


@pytest.mark.slow
def test_push_sweep_on_fetch():
    from rcnf_gym.envs.fetch_env import FetchPickPlaceEnv

    base = FetchPickPlaceEnv(terminate_on_success=False, horizon=None)
    try:
        # the family's default: straight down on Fetch (LIBERO's 0.8 share drops 5 of these 10 cubes
        # over the table's edge: Fetch's cubes start near it, lifted 30 cm); all down keeps 10/10
        env = AnomalyInjectionWrapper(base, Push())
        results = sweep(env, FETCH_TASK_INDEX, list(range(40, 50)), 200)
        env.reset(seed=0)  # Fetch's own reset keeps xfrc_applied: the anomaly's undo clears it
        assert not base.mj_data.xfrc_applied.any() and not base.mj_data.qfrc_applied.any()
        assert base.snapshot.changed_fields() == []
    finally:
        base.close()
    assert sum(r["ok"] for r in results.values()) >= 9, results

"""One expert episode: roll a scripted expert out in an env and record everything a file keeps.

:func:`run_expert_episode` records per frame the actions, robot state, points, object poses, the
expert's phase, success and the simulator state (and, under an anomaly, its labels); the episode
ends when the expert is done and has idled :data:`IDLE_STEPS` steps, or after the task's
``max_steps`` (:data:`~rcnf_gym.constants.HORIZON` on LIBERO).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rcnf_gym.constants import HORIZON
from rcnf_gym.data.jobs import EpisodeJob, split_of
from rcnf_gym.envs.tasks import task_by_index

MAX_STEPS = HORIZON  # the name importers know
IDLE_STEPS = 10  # steps after the expert is done, before success is read


def run_expert_episode(env, expert, job: EpisodeJob) -> dict[str, Any]:
    """Roll the expert out for one job; returns the episode dict with ``attrs`` (success, reason).

    Under an :class:`~rcnf_gym.wrappers.AnomalyInjectionWrapper` the per-frame ``anomaly_label`` and
    the anomaly's ``t_anomaly`` and parameters are recorded too.
    """
    from rcnf_gym.envs.adapter import adapter_for

    obs, info = env.reset(seed=job.seed, options={"init_state_id": job.init_state_id})
    expert.reset(job.seed)
    max_steps = env.unwrapped.spec_task.max_steps
    names = list(env.unwrapped.spec_task.object_names)
    rec: dict[str, list] = {
        k: [] for k in ("actions", "robot_state", "points", "object_poses", "phase", "is_success")
    }
    labelled = "anomaly_label" in info  # under an AnomalyInjectionWrapper: record the labels too
    if labelled:
        rec["anomaly_label"], rec["anomaly_active"] = [], []
    rec["states"] = []
    scene = adapter_for(env)
    idle = 0
    for _ in range(max_steps):
        action = np.asarray(expert(obs, info), dtype=np.float32)
        rec["actions"].append(action)
        rec["robot_state"].append(obs["robot_state"])
        rec["points"].append(obs["points"])
        rec["object_poses"].append([info["object_poses"].get(n, np.full(7, np.nan)) for n in names])
        rec["phase"].append(expert.phase)
        rec["is_success"].append(bool(info["is_success"]))
        rec["states"].append(scene.get_sim_state())
        if labelled:
            rec["anomaly_label"].append(info["anomaly_label"])
            rec["anomaly_active"].append(info["anomaly_active"])
        obs, _, _, truncated, info = env.step(action)
        if truncated:  # the anomaly's own scenario is over (the env itself has no horizon here)
            break
        if expert.done:
            idle += 1
            if idle >= IDLE_STEPS:
                break
    success = bool(info["is_success"]) and expert.done
    if labelled and env.anomaly.finished:
        reason = "the anomaly's scenario ended the episode"
    elif not expert.done:
        driver = getattr(expert, "driver", "expert")  # a learned policy says "policy"
        reason = f"{driver} not done after {max_steps} steps (stuck in phase {expert.phase!r})"
    elif not info["is_success"]:
        reason = "the env's own success check is false after release and retreat"
    else:
        reason = ""
    episode = {k: np.asarray(v) for k, v in rec.items()}
    if labelled:
        episode["anomaly_label"] = episode["anomaly_label"].astype(np.int8)
        episode["anomaly_active"] = episode["anomaly_active"].astype(bool)
    episode["object_names"] = names
    episode["attrs"] = {
        "task_index": job.task_index,
        "task_name": env.unwrapped.spec_task.name,
        "prompt": env.unwrapped.spec_task.prompt,
        "init_state_id": job.init_state_id,
        "seed": job.seed,
        "split": split_of(job.init_state_id),
        "success": success,
        "reason": reason,
        "expert_params": expert.params,
    }
    if labelled:
        anomaly = env.anomaly
        episode["attrs"].update(
            anomaly_type=anomaly.name,
            t_anomaly=int(env.t_anomaly),
            anomaly_params=anomaly.params(),
            anomaly_outcome=env.anomaly_outcome(),
        )
    return episode


def make_task_env(task_index: int, **env_kwargs: Any):
    """The unwrapped env of any task index (:func:`~rcnf_gym.envs.tasks.task_by_index`): a LiberoEnv,
    or a FetchPickPlaceEnv for the Fetch task."""
    spec = task_by_index(task_index)
    if spec.family == "fetch":
        from rcnf_gym.envs.fetch_env import FetchPickPlaceEnv

        return FetchPickPlaceEnv(task=spec.index, **env_kwargs)
    from rcnf_gym.envs.libero_env import LiberoEnv

    return LiberoEnv(task=spec.name, **env_kwargs)  # by name: an index means a LIBERO-10 index (0-9)

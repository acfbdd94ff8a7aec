"""The worker side of a collection: one env per process, one job at a time, and the pool that runs them.

A worker keeps one env (:data:`_WORKER_ENVS`), rebuilt only when the task changes, runs a job
(:func:`collect_one`) and writes its part file or failure record itself, so the parent only
counts. :func:`run_jobs` runs the jobs in this process or in spawned workers that exit when this
process dies (:func:`~rcnf_gym._workers.process_pool`).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from concurrent.futures import as_completed
from dataclasses import asdict
from pathlib import Path
from typing import Any

from rcnf_gym.data.episodes import write_episode_file
from rcnf_gym.data.jobs import EpisodeJob
from rcnf_gym.data.parts import write_text_atomic
from rcnf_gym.data.rollout import make_task_env, run_expert_episode

_WORKER_ENVS: dict[int, Any] = {}


def close_worker_envs() -> None:
    """Close the env this process keeps for collection (``workers=1`` keeps it in the caller's
    process; a LIBERO scene holds ~2 GB until closed)."""
    for old in _WORKER_ENVS.values():
        old.close()
    _WORKER_ENVS.clear()


def _worker_env(task_index: int, env_kwargs: dict):
    """One env per worker process, rebuilt only when the task changes (scenes cost ~2 GB)."""
    if task_index not in _WORKER_ENVS:
        close_worker_envs()
        _WORKER_ENVS[task_index] = make_task_env(
            task_index, terminate_on_success=False, horizon=None, **env_kwargs
        )
    return _WORKER_ENVS[task_index]


def collect_one(
    job: EpisodeJob,
    parts_dir: str,
    env_kwargs: dict,
    keep_unverified: bool = False,
    policy: str | None = None,
    keep_failures: bool = False,
) -> dict[str, Any]:
    """Run one job and write its part file (episode) or failure record; returns a summary.

    An anomalous episode is kept when its anomaly triggered and its outcome check did not fail
    (``keep_unverified``: kept all the same, its ``anomaly_outcome`` saying ``verified: false``).
    ``policy`` (a trained policy's path, :mod:`rcnf_gym.policies`) drives the episode instead of
    the scripted expert (the summary's ``policy_success`` says whether it succeeded); with
    ``keep_failures`` its normal episodes are kept whether they succeed or fail, since a learned
    policy's own failures are what a policy benchmark measures.
    """
    from rcnf_gym.data.wrong_task import WRONG_TASK, run_wrong_task_episode
    from rcnf_gym.experts import make_expert

    env = _worker_env(job.task_index, env_kwargs)
    if job.anomaly and job.anomaly != WRONG_TASK:
        from rcnf_gym.wrappers.anomaly_injection import AnomalyInjectionWrapper

        env = AnomalyInjectionWrapper(env, job.anomaly, **dict(job.anomaly_kwargs))
    try:
        if job.anomaly == WRONG_TASK:  # not an env anomaly: another task's expert drives
            episode = run_wrong_task_episode(env, job)
        elif policy:
            from rcnf_gym.policies.runtime import PolicyFactory

            episode = run_expert_episode(env, PolicyFactory(policy)(job.task_index, job.seed), job)
        else:
            episode = run_expert_episode(env, make_expert(job.task_index), job)
        length = len(episode["actions"])
        verified = None
        if job.anomaly:  # anomalous episodes are kept if the anomaly happened and did what it says
            outcome = episode["attrs"].get("anomaly_outcome") or {}
            verified = outcome.get("verified")
            if episode["attrs"]["t_anomaly"] < 0:
                success, reason = False, "the anomaly never triggered"
            elif verified is False and not keep_unverified:
                measured = {k: v for k, v in outcome.items() if k != "verified"}
                success, reason = False, f"the anomaly's outcome was not verified ({measured})"
            else:
                success, reason = True, ""
        elif policy and keep_failures:  # kept either way: the policy's own success is the label
            success, reason = True, ""
        else:
            success, reason = episode["attrs"]["success"], episode["attrs"]["reason"]
    except Exception as err:  # a broken episode is reported, never kept
        episode, success, reason, length, verified = None, False, f"{type(err).__name__}: {err}", 0, None
    parts = Path(parts_dir)
    summary = {**asdict(job), "name": job.name, "success": success, "reason": reason, "length": length}
    if policy and episode is not None:
        summary["policy_success"] = bool(episode["attrs"]["success"])
    if job.anomaly:
        summary["verified"] = verified
        summary["anomaly_type"] = (
            episode["attrs"].get("anomaly_type", job.anomaly) if episode else job.anomaly
        )
    if success:
        write_episode_file(parts / f"{job.name}.h5", [(job.name, episode)], {"part": True})
    else:
        write_text_atomic(parts / f"{job.name}.failed.json", json.dumps(summary))
    return summary


def run_jobs(
    jobs: Sequence[EpisodeJob],
    parts_dir: str | Path,
    env_kwargs: dict,
    keep_unverified: bool = False,
    workers: int = 1,
    on_summary: Callable[[dict[str, Any]], None] | None = None,
    policy: str | None = None,
    keep_failures: bool = False,
) -> list[dict[str, Any]]:
    """:func:`collect_one` for every job, here (``workers <= 1``) or in ``workers`` spawned processes;
    the summaries in the order they finish (each also handed to ``on_summary`` as it arrives)."""
    from rcnf_gym._workers import process_pool

    summaries: list[dict[str, Any]] = []

    def _done(summary: dict[str, Any]) -> None:
        summaries.append(summary)
        if on_summary is not None:
            on_summary(summary)

    if workers <= 1:
        for job in jobs:
            _done(collect_one(job, str(parts_dir), env_kwargs, keep_unverified, policy, keep_failures))
        return summaries
    with process_pool(workers) as pool:
        futures = [
            pool.submit(collect_one, job, str(parts_dir), env_kwargs, keep_unverified, policy, keep_failures)
            for job in jobs
        ]
        for fut in as_completed(futures):
            _done(fut.result())
    return summaries

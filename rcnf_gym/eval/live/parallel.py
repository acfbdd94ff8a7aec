"""Task-parallel execution: the live jobs grouped by task, each task run by the vectorised runner
here or on a backend's workers, and the kept episodes turned into the evaluation's
:class:`~rcnf_gym.eval.metrics.EpisodeScores`.

A LIBERO scene is built for one task, so a sub-env keeps its task for its whole life: each task
runs in its own vector env (:func:`~rcnf_gym.eval.live.runner.run_task`), one task after another
in this process, or one task a unit of work on a backend (:mod:`rcnf_gym.eval.backends`), where it
runs exactly as here. The results come back in job order either way.

>>> from rcnf_gym.data.collect import EpisodeJob
>>> sorted(jobs_by_task([EpisodeJob(5, 0, 1), EpisodeJob(2, 0, 1), EpisodeJob(5, 1, 1)]).items())[1][0]
5
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from rcnf_gym.data.collect import MAX_STEPS, EpisodeJob
from rcnf_gym.data.wrong_task import WRONG_TASK, wrong_task_expert
from rcnf_gym.eval.live.envs import PolicyFactory, WrongTaskFactory, make_live_env
from rcnf_gym.eval.live.episodes import LiveEpisode
from rcnf_gym.eval.live.runner import NoBar, run_task
from rcnf_gym.eval.metrics import EpisodeScores
from rcnf_gym.monitoring import threshold_at

if TYPE_CHECKING:
    from rcnf_gym.eval.backends import Backend


def jobs_by_task(jobs: Sequence[EpisodeJob]) -> dict[int, list[EpisodeJob]]:
    """The jobs grouped by task index, in order of first appearance (each group in job order)."""
    by_task: dict[int, list[EpisodeJob]] = {}
    for job in jobs:
        by_task.setdefault(job.task_index, []).append(job)
    return by_task


def run_live(
    detectors: Mapping[str, Any],
    jobs: Sequence[EpisodeJob],
    num_envs: int = 2,
    policy_factory: PolicyFactory | None = None,
    max_steps: int = MAX_STEPS,
    env_kwargs: dict | None = None,
    env_factory: Callable[..., gym.Env] = make_live_env,
    threshold: float | dict | None = None,
    vectorization: str = "async",
    progress: bool = True,
    backend: Backend | None = None,
    wrong_task_factory: WrongTaskFactory | None = None,
    unverified: bool = False,
) -> tuple[dict[str, list[EpisodeScores]], list[LiveEpisode]]:
    """Roll the jobs out and score every frame; returns the kept episodes per detector (in job
    order) and every episode's record.

    Args:
        detectors: name -> :class:`~rcnf_gym.detectors.Detector` (scored in this process).
        jobs: what to roll out, e.g. :func:`~rcnf_gym.data.benchmark.benchmark_jobs`.
        num_envs: sub-envs per task (fewer if a task has fewer jobs).
        policy_factory: ``(task_index, seed) -> policy`` for each episode, a policy being a callable
            ``(obs, info) -> action`` of one sub-env, optionally with ``done`` (the episode ends
            ``IDLE_STEPS`` steps after it turns True) and ``phase``; default: the scripted experts.
        max_steps: actions per episode at most (the sub-env's ``TimeLimit`` too).
        env_kwargs: LiberoEnv keyword arguments (``point_source``, ``num_points``, ...).
        env_factory: ``(task, max_steps, env_kwargs) -> env``, picklable (it runs in spawned
            processes), with an ``AnomalyInjectionWrapper`` in the stack; default
            :func:`make_live_env`. Add wrappers (recovery, ...) here.
        threshold: the monitor's ``threshold`` (None: each detector's calibrated one).
        vectorization: ``"async"`` (``AsyncVectorEnv``, spawned) or ``"sync"`` (in this process).
        backend: where the tasks run (:func:`~rcnf_gym.eval.backends.make_backend`; default: one
            after another in this process). Each task is one unit of work, run on a worker exactly
            as here (its own vector env of ``num_envs`` sub-envs, the same round robin, the
            detectors shipped as their checkpoints), so the episodes and every record are the same;
            ``policy_factory`` and ``env_factory`` travel to the workers and must be picklable.
        wrong_task_factory: ``job -> policy`` for wrong-task jobs, a policy that drives the book
            task's env as another task would and says where it parted from the intended task
            (``t_part``, ``-1`` if never; optionally ``phase_at_parting``); default (with the
            default ``policy_factory`` only): :func:`~rcnf_gym.data.wrong_task.wrong_task_expert`.
        unverified: also keep anomalous episodes whose anomaly's outcome check failed (by
            default they are left out, as ``build-benchmark`` leaves them out of its file).
    """
    if num_envs < 1:
        raise ValueError(f"num_envs={num_envs}; expected at least 1")
    if vectorization not in ("async", "sync"):
        raise ValueError(f"vectorization={vectorization!r}; expected 'async' or 'sync'")
    if wrong_task_factory is None and any(j.anomaly == WRONG_TASK for j in jobs):
        if policy_factory is not None:
            raise ValueError(
                "wrong-task jobs are driven by a policy of another task, which says where it parted "
                "from the intended one (t_part); with your own policy_factory, pass a "
                "wrong_task_factory (job -> policy) too"
            )
        wrong_task_factory = wrong_task_expert
    if not detectors:
        raise ValueError("no detectors given; expected at least one")
    if max_steps < 1:
        raise ValueError(f"max_steps={max_steps}; expected at least 1")
    if policy_factory is None:
        from rcnf_gym.experts import make_expert

        policy_factory = make_expert
    from tqdm import tqdm

    by_task = jobs_by_task(jobs)
    bar = tqdm(total=len(jobs), unit="ep", desc="live", disable=not progress)
    settings = {
        "num_envs": num_envs,
        "policy_factory": policy_factory,
        "wrong_task_factory": wrong_task_factory,
        "max_steps": max_steps,
        "env_kwargs": dict(env_kwargs or {}),
        "env_factory": env_factory,
        "vectorization": vectorization,
        "unverified": unverified,
    }
    episodes: list[LiveEpisode] = []
    if backend is None or backend.in_process:
        for task, task_jobs in by_task.items():
            episodes += run_task(detectors, task, task_jobs, bar=bar, **settings)
    else:
        from rcnf_gym.eval.backends import ship_detectors

        shared = {**settings, "detectors": ship_detectors(detectors)}
        done = lambda i, result: bar.update(len(result))  # noqa: E731
        cpus = num_envs if vectorization == "async" else 1  # the sub-env processes
        for result in backend.map(live_task, list(by_task.items()), shared, num_cpus=cpus, on_result=done):
            episodes += result
    bar.close()
    order = {job.name: k for k, job in enumerate(jobs)}
    episodes.sort(key=lambda e: order[e.job.name])
    return scored_episodes(detectors, episodes, threshold), episodes


def scored_episodes(
    detectors: Mapping[str, Any], episodes: Sequence[LiveEpisode], threshold: float | dict | None = None
) -> dict[str, list[EpisodeScores]]:
    """The kept episodes as each detector's :class:`~rcnf_gym.eval.metrics.EpisodeScores`, their
    thresholds :func:`~rcnf_gym.monitoring.threshold_at` every frame (as the monitors give them)."""
    scored: dict[str, list[EpisodeScores]] = {name: [] for name in detectors}
    for e in episodes:
        if not e.kept:
            continue
        for name, detector in detectors.items():
            scores = np.asarray(e.scores[name], dtype=np.float64)
            scored[name].append(
                EpisodeScores(
                    name=e.job.name,
                    task=e.task_name,
                    anomaly=e.anomaly_type or e.job.anomaly,
                    scores=scores,
                    labels=np.asarray(e.labels, dtype=np.int64),
                    threshold=threshold_at(detector, e.task_name, np.arange(len(scores)), threshold),
                    t_anomaly=e.t_anomaly if e.job.anomaly else -1,
                    params=dict(e.params),
                    verified=e.outcome.get("verified"),
                )
            )
    return scored


def live_task(shared: Mapping[str, Any], item: tuple[int, list[EpisodeJob]]) -> list[LiveEpisode]:
    """A backend's unit of live work: one task's jobs (``item``: the task and its jobs), rolled out
    and scored in a worker as :func:`run_live` does it in one process."""
    from rcnf_gym.eval.backends import worker_detectors

    detectors = worker_detectors(shared["detectors"])
    settings = {k: v for k, v in shared.items() if k != "detectors"}
    task, jobs = item
    finished = run_task(detectors, task, jobs, bar=NoBar(), **settings)
    for episode in finished:
        episode.policy = None  # stays in the worker (it may hold what does not pickle)
    return finished

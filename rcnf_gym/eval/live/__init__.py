"""``rcnf-gym evaluate --live``: the benchmark's episodes as real rollouts in gymnasium vector envs.

The jobs are :func:`~rcnf_gym.data.benchmark.benchmark_jobs`' (the tasks, init states, seeds and
anomalies ``build-benchmark`` rolls out). Each task runs in its own vector env of spawned sub-envs;
every reset gets its job's seed, init state and anomaly, so an episode depends on its job alone:
live results are reproducible per job seed, and a scripted expert's live episode is the offline
benchmark's. Every frame is scored through the monitoring core (:mod:`rcnf_gym.monitoring`), from
the window every monitor and the offline scoring use, with the same thresholds. Episodes are kept
by the benchmark's rule; wrong-task jobs (:func:`~rcnf_gym.data.wrong_task.wrong_task_jobs`) run
in the book task's env with another task's policy. The per-frame scores and labels go through the
offline evaluation's :func:`~rcnf_gym.eval.evaluate.write_evaluation`, so the output files have
the same layout.

The package, one job a module:

- :mod:`~rcnf_gym.eval.live.envs`: the sub-envs, a job's reset options, one sub-env's obs/info;
- :mod:`~rcnf_gym.eval.live.episodes`: an episode's record and the rule that keeps it;
- :mod:`~rcnf_gym.eval.live.runner`: one task's jobs in one vector env, every frame scored;
- :mod:`~rcnf_gym.eval.live.parallel`: the tasks one after another or on a backend's workers;
- here: :func:`evaluate_live`, the tables, JSON and plots.

>>> split_evenly(list(range(7)), 3)
[[0, 3, 6], [1, 4], [2, 5]]
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from rcnf_gym.data.collect import MAX_STEPS, EpisodeJob
from rcnf_gym.data.episodes import json_default
from rcnf_gym.data.wrong_task import WRONG_TASK, WRONG_TASK_BENCHMARK
from rcnf_gym.eval.failure_prediction import POLICY_CALIBRATED
from rcnf_gym.eval.live.envs import (
    FETCH_LIVE_ENV_ID,
    LIVE_ENV_ID,
    Policy,
    PolicyFactory,
    QueuedResetOptions,
    WrongTaskFactory,
    job_reset_options,
    make_live_env,
    split_evenly,
    sub_info,
    sub_obs,
)
from rcnf_gym.eval.live.episodes import LiveEpisode
from rcnf_gym.eval.live.parallel import live_task, run_live, scored_episodes
from rcnf_gym.monitoring import detector_warmup, threshold_at

if TYPE_CHECKING:
    from rcnf_gym.eval.backends import Backend

__all__ = [
    "FETCH_LIVE_ENV_ID",
    "LIVE_ENV_ID",
    "LiveEpisode",
    "Policy",
    "PolicyFactory",
    "QueuedResetOptions",
    "WrongTaskFactory",
    "evaluate_live",
    "job_reset_options",
    "live_task",
    "make_live_env",
    "run_live",
    "scored_episodes",
    "split_evenly",
    "sub_info",
    "sub_obs",
]


def evaluate_live(
    detectors: Sequence[str | Path] | Mapping[str, Any],
    out_dir: str | Path,
    tasks: Sequence[int] = (5,),
    episodes: int = 10,
    jobs: Sequence[EpisodeJob] | None = None,
    num_envs: int = 2,
    policy_factory: PolicyFactory | None = None,
    max_steps: int = MAX_STEPS,
    env_kwargs: dict | None = None,
    env_factory: Callable[..., gym.Env] = make_live_env,
    threshold: float | dict | None = None,
    vectorization: str = "async",
    progress: bool = True,
    backend: Backend | None = None,
    split: str | None = None,
    wrong_task_factory: WrongTaskFactory | None = None,
    unverified: bool = False,
    calibration: str | Path | None = None,
    alpha: float = 0.05,
) -> dict:
    """The offline evaluation's tables, JSON and plots, from live rollouts of the benchmark's jobs.

    ``detectors``: checkpoint paths / run directories (as ``evaluate``), or name -> detector.
    ``jobs`` (default: ``benchmark_jobs(tasks, episodes, split)``, the ``build-benchmark`` job list) and
    the rest as :func:`run_live`. ``split`` (default ``"test"``) names the results' split; given
    ``jobs``, it is read off their init states, and a ``split`` that disagrees is a ``ValueError``.
    Wrong-task jobs (``wrong_task_jobs``) give the wrong-task rollouts' tables; they cannot be
    mixed with the benchmark's env anomalies in one evaluation.
    ``calibration``: a policy-rollout file of the calibration init states (``build-benchmark
    --policy RUN --split calib``): each detector gets a second row, ``"NAME (policy-calibrated)"``,
    the same scores against thresholds recalibrated at ``alpha`` on the policy's successful
    rollouts there (:func:`~rcnf_gym.eval.failure_prediction.policy_calibrated`), so that the
    per-episode rates measure the anomaly rather than the policy's distance from the experts.
    Also writes ``live_episodes.json``: every episode's job, sub-env, length, ``t_anomaly``,
    parameters and whether it was kept (and why not). Returns the results.
    """
    from rcnf_gym.eval.evaluate import is_rcnf, write_evaluation

    if not isinstance(detectors, Mapping):
        from rcnf_gym.detectors import load
        from rcnf_gym.eval.evaluate import check_detectors, checkpoint_path

        names = check_detectors(detectors, calibrated=threshold is None)  # there, calibrated, named once
        detectors = {name: load(checkpoint_path(p)) for name, p in zip(names, detectors, strict=True)}
    copies, refused = {}, {}
    if calibration is not None and threshold is not None:
        raise ValueError(
            f"threshold={threshold!r} and calibration={str(calibration)!r}: the policy-calibrated rows "
            "take their thresholds from the calibration file; give one of them"
        )
    if calibration is not None:
        from rcnf_gym.errors import check_fraction
        from rcnf_gym.eval.failure_prediction import check_policy_rollouts, policy_calibrated

        check_fraction("--alpha", alpha)
        check_policy_rollouts(calibration, "--calibration", split="calib")
        copies, refused = policy_calibrated(detectors, calibration, alpha)
    from rcnf_gym.data.benchmark import benchmark_jobs, jobs_split

    if jobs is None:
        split = split or "test"
        jobs = benchmark_jobs(tasks, episodes, split=split)
    else:
        split = jobs_split(jobs, split)
    benchmark = None
    if any(j.anomaly == WRONG_TASK for j in jobs):
        others = sorted({j.anomaly for j in jobs} - {"", WRONG_TASK})
        if others:
            raise ValueError(
                f"the jobs mix wrong-task rollouts with the anomalies {others}; evaluate the "
                "LIBERO-Anomaly-10 jobs and the wrong-task ones separately"
            )
        benchmark = WRONG_TASK_BENCHMARK
    scored, records = run_live(  # (looked up here at call time: tests spy on it)
        detectors,
        jobs,
        num_envs=num_envs,
        policy_factory=policy_factory,
        max_steps=max_steps,
        env_kwargs=env_kwargs,
        env_factory=env_factory,
        threshold=threshold,
        vectorization=vectorization,
        progress=progress,
        backend=backend,
        wrong_task_factory=wrong_task_factory,
        unverified=unverified,
    )
    for name in list(scored):  # the same scores, the recalibrated thresholds
        twin = copies.get(POLICY_CALIBRATED.format(name))
        if twin is not None:
            scored[POLICY_CALIBRATED.format(name)] = [
                replace(e, threshold=threshold_at(twin, e.task, np.arange(len(e.scores))))
                for e in scored[name]
            ]
    every = {**detectors, **copies}
    warmups = {name: detector_warmup(every[name]) for name in scored}
    ablations = [name for name, d in detectors.items() if is_rcnf(d)]  # Table 2: each RC-NF once
    results = write_evaluation(scored, warmups, out_dir, ablations, split=split, benchmark=benchmark)
    if calibration is not None:
        from rcnf_gym.eval.failure_prediction import not_recalibrated_notes

        md = Path(out_dir) / "results.md"
        md.write_text(
            md.read_text()
            + f"\npolicy-calibrated rows: thresholds from {Path(calibration).name} at alpha = {alpha}\n"
            + not_recalibrated_notes(refused)
        )
    path = Path(out_dir) / "live_episodes.json"
    path.write_text(json.dumps([e.summary() for e in records], indent=1, default=json_default))
    return results

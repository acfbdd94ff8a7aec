"""Collecting expert demonstrations and benchmark rollouts: :func:`collect` runs jobs into a file.

Every episode is a job ``(task, init state, seed[, anomaly])`` (:mod:`rcnf_gym.data.jobs`), rolled
out by a scripted expert (:mod:`rcnf_gym.data.rollout`) in worker processes
(:mod:`rcnf_gym.data.worker`) that write one part file per finished episode beside the output;
a rerun skips the jobs that already have one, and the parts are merged into ``<out>`` at the end
(:mod:`rcnf_gym.data.parts`). Only successful episodes are kept; failures are reported with their
task, init state, seed and reason (and saved to ``<out>.failures.json``).

The names of those modules are importable from here too, as before the split:

>>> from rcnf_gym.data.collect import SPLITS, demo_jobs, split_of
>>> split_of(35), len(demo_jobs([5], 3)), sorted(SPLITS)[0]
('calib1', 3, 'calib1')
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rcnf_gym.data.episodes import DEMONSTRATIONS, check_append_compatible, episode_index
from rcnf_gym.data.jobs import (
    DEMO_SPLITS,
    SEED_BASE,
    SPLITS,
    EpisodeJob,
    demo_jobs,
    parse_tasks,
    split_of,
)
from rcnf_gym.data.parts import done_jobs, merge, output_attrs, parts_dir_for
from rcnf_gym.data.rollout import IDLE_STEPS, MAX_STEPS, make_task_env, run_expert_episode
from rcnf_gym.data.worker import collect_one, run_jobs
from rcnf_gym.envs.tasks import ALL_TASKS, FETCH_TASKS, INDEXED_TASKS, LIBERO10_TASKS

__all__ = [
    "ALL_TASKS",
    "DEMO_SPLITS",
    "FETCH_TASKS",
    "IDLE_STEPS",
    "INDEXED_TASKS",
    "LIBERO10_TASKS",
    "MAX_STEPS",
    "SEED_BASE",
    "SPLITS",
    "EpisodeJob",
    "collect",
    "collect_one",
    "demo_jobs",
    "done_jobs",
    "make_task_env",
    "merge",
    "parse_tasks",
    "parts_dir_for",
    "run_expert_episode",
    "run_jobs",
    "split_of",
]


def collect(
    jobs: Sequence[EpisodeJob],
    out: str | Path,
    workers: int = 2,
    env_kwargs: dict | None = None,
    progress: bool = True,
    file_attrs: dict | None = None,
    keep_unverified: bool = False,
    policy: str | None = None,
    keep_failures: bool = False,
) -> dict[str, Any]:
    """Run the jobs not yet done, then merge everything into ``out``; returns a report (with the
    anomalies' verified rates, :func:`~rcnf_gym.data.verification.verification_rates`, when the jobs
    have anomalies; ``keep_unverified``, ``policy`` and ``keep_failures``: see :func:`~rcnf_gym.data.worker.collect_one`;
    with a policy, the report's ``policy_success`` counts its successful episodes of those run now).

    Workers (``workers > 1``) are spawned processes that exit if this one dies; an interrupted
    collection resumes from its part files on the next call with the same ``out``.
    """
    from tqdm import tqdm

    out = Path(out)
    env_kwargs = dict(env_kwargs or {})
    file_attrs = dict(file_attrs or {})
    _check_appendable(out, output_attrs(env_kwargs, file_attrs))
    parts = parts_dir_for(out)
    parts.mkdir(parents=True, exist_ok=True)
    finished, failures = done_jobs(out)
    todo = [j for j in jobs if j.name not in finished]
    bar = tqdm(
        total=len(jobs), initial=len(jobs) - len(todo), unit="ep", desc="collect", disable=not progress
    )
    failed_before = {f["name"] for f in failures}
    ok = sum(1 for j in jobs if j.name in finished and j.name not in failed_before)

    def _update(summary: dict) -> None:
        nonlocal ok
        ok += bool(summary.get("policy_success", summary["success"]))
        bar.update(1)
        bar.set_postfix(success=f"{ok}/{bar.n}")
        if not summary["success"]:
            bar.write(
                f"failed: task {summary['task_index']} init {summary['init_state_id']} seed {summary['seed']}: {summary['reason']}"
            )

    summaries = run_jobs(
        todo,
        parts,
        env_kwargs,
        keep_unverified,
        workers=workers,
        on_summary=_update,
        policy=policy,
        keep_failures=keep_failures,
    )
    bar.close()
    failures += [s for s in summaries if not s["success"]]
    rates = merge(out, jobs, failures, env_kwargs, file_attrs)
    report = {"jobs": len(jobs), "ran": len(todo), "kept": len(episode_index(out)), "failures": failures}
    if any(j.anomaly for j in jobs):
        report["verification"] = rates
    if policy:
        report["policy_success"] = sum(bool(s.get("policy_success")) for s in summaries)
    return report


def _check_appendable(out: Path, attrs: dict[str, Any]) -> None:
    """Refuse, before any work, to append to a file that holds another kind of episode (demonstrations
    vs. a benchmark, another split or suite, other points): :func:`~rcnf_gym.data.episodes.check_append_compatible`
    with the attributes this collection would write (``attrs``, :func:`~rcnf_gym.data.parts.output_attrs`)."""
    check_append_compatible(
        out,
        kind=str(attrs.get("benchmark", DEMONSTRATIONS)),
        split=attrs.get("benchmark_split"),
        suite=attrs.get("benchmark_suite"),
        num_points=attrs["num_points"],
        point_source=attrs["point_source"],
    )

"""Wrong-task rollouts: the book task's scene and instruction, a variant task's expert at the wheel.

The paper's Spatial Misalignment is the robot carrying the book to the front, left or right
compartment while the prompt says *back*. ``build-benchmark`` makes it by letting the anomaly's own
controller take over mid-carry; here the whole episode is the variant task's own scripted expert
(tasks 10-12), run in the book task's env (task 5), so the wrong motion is an in-domain trajectory of
another task, as a policy that follows the wrong instruction would make it.

``t_anomaly`` is where the two trajectories part: the back-compartment expert, drawn with the same
seed, is stepped on the same observations as a shadow, and the first step where its action differs
from the variant's is ``t_anomaly`` (frames from there on are labelled abnormal). Both experts draw
the same per-episode parameters from the seed, so they agree until their plans do.

>>> jobs = wrong_task_jobs(episodes=2)
>>> sorted({dict(j.anomaly_kwargs).get("compartment", "") for j in jobs}), len(jobs)
(['', 'front', 'left', 'right'], 12)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rcnf_gym.data.benchmark import BENCHMARK_SPLITS
from rcnf_gym.data.collect import SEED_BASE, SPLITS, EpisodeJob
from rcnf_gym.envs.tasks import BOOK_TASK_INDEX
from rcnf_gym.experts import make_expert
from rcnf_gym.experts.book import COMPARTMENTS as EXPERT_COMPARTMENTS

WRONG_TASK = "wrong_task"
WRONG_TASK_BENCHMARK = "LIBERO-Anomaly-10 wrong-task rollouts"
"""the ``benchmark`` attribute of a file of them (``build-benchmark --wrong-task``)"""
VARIANT_OF = {where: task for task, where in EXPERT_COMPARTMENTS.items() if task != BOOK_TASK_INDEX}
"""compartment -> the variant task whose expert puts the book there (left 10, front 11, right 12)"""
ACTION_TOLERANCE = 1e-6  # actions closer than this count as the same


def wrong_task_jobs(episodes: int = 10, split: str = "test") -> list[EpisodeJob]:
    """``episodes`` wrong-task rollouts per wrong compartment on the book task, and as many normal ones.

    Init states and split as :func:`~rcnf_gym.data.benchmark.benchmark_jobs`; seeds of their own
    (``SEED_BASE["wrong_task"]``), so no episode repeats one of the benchmark's.
    """
    if episodes < 1:
        raise ValueError(f"episodes={episodes}; expected at least 1 per compartment")
    if split not in BENCHMARK_SPLITS:
        raise ValueError(f"split={split!r}; expected one of {list(BENCHMARK_SPLITS)}")
    pool = SPLITS[split]
    seed = SEED_BASE["wrong_task"] + (0 if split == "test" else 500_000)
    variants = [(WRONG_TASK, (("compartment", c),)) for c in sorted(VARIANT_OF)]
    jobs = []
    for counter, (anomaly, kwargs) in enumerate(
        [v for v in variants for _ in range(episodes)] + [("", ())] * (len(variants) * episodes)
    ):
        jobs.append(EpisodeJob(BOOK_TASK_INDEX, pool[counter % len(pool)], seed + counter, anomaly, kwargs))
    return jobs


class ShadowedExpert:
    """The variant's expert acting, the intended task's expert shadowing it on the same observations.

    Acts exactly as ``actual``; ``t_part`` is the first step whose action differs from what
    ``intended`` would have done (``-1`` while they agree), ``phase_at_parting`` the acting expert's
    phase at that step. The shadow stops at the parting.
    """

    def __init__(self, actual, intended) -> None:
        self.actual, self.intended = actual, intended
        self.t_part, self.step, self.phase_at_parting = -1, 0, ""

    def reset(self, seed: int | None = None) -> None:
        self.actual.reset(seed)
        self.intended.reset(seed)
        self.t_part, self.step, self.phase_at_parting = -1, 0, ""

    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        action = np.asarray(self.actual(obs, info), dtype=np.float32)
        if self.t_part < 0:
            shadow = np.asarray(self.intended(obs, info), dtype=np.float32)
            if np.abs(action - shadow).max() > ACTION_TOLERANCE:
                self.t_part, self.phase_at_parting = self.step, str(self.actual.phase)
        self.step += 1
        return action

    @property
    def done(self) -> bool:
        return self.actual.done

    @property
    def phase(self) -> str:
        return self.actual.phase

    @property
    def params(self) -> dict[str, Any]:
        return self.actual.params


def job_compartment(job: EpisodeJob) -> str:
    """The wrong compartment a wrong-task job drives the book to; a clear error for any other job."""
    where = dict(job.anomaly_kwargs).get("compartment")
    if job.anomaly != WRONG_TASK or job.task_index != BOOK_TASK_INDEX or where not in VARIANT_OF:
        raise ValueError(
            f"a wrong-task job runs on the book task ({BOOK_TASK_INDEX}) towards one of "
            f"{sorted(VARIANT_OF)}; got task {job.task_index}, anomaly {job.anomaly!r}, compartment {where!r}"
        )
    return where


def wrong_task_expert(job: EpisodeJob) -> ShadowedExpert:
    """The policy of a wrong-task job: the variant task's expert, the book task's shadowing it, both
    drawn from the job's seed (also ``run_live``'s default ``wrong_task_factory``)."""
    where = job_compartment(job)
    return ShadowedExpert(make_expert(VARIANT_OF[where], job.seed), make_expert(BOOK_TASK_INDEX, job.seed))


def parting_labels(length: int, t_part: int) -> np.ndarray:
    """Per-frame labels of a wrong-task episode: abnormal from the parting on (none if it never parts).

    >>> parting_labels(5, 3).tolist(), parting_labels(3, -1).tolist()
    ([0, 0, 0, 1, 1], [0, 0, 0])
    """
    return ((np.arange(length) >= t_part) & (t_part >= 0)).astype(np.int8)


def wrong_task_params(job: EpisodeJob, policy: Any, info: dict) -> dict[str, Any]:
    """The ``anomaly_params`` of a wrong-task episode: its compartment and expert task, the phase at
    the parting, and whether the book ended in the wrong compartment (``info``: the env's, with
    ``regions`` and ``object_poses``, at the episode's end)."""
    where = job_compartment(job)
    return {
        "compartment": where,
        "expert_task": VARIANT_OF[where],
        "phase_at_parting": str(getattr(policy, "phase_at_parting", "")),
        "book_in_wrong_compartment": book_in_region(info, where),
    }


def run_wrong_task_episode(env, job: EpisodeJob) -> dict[str, Any]:
    """Roll out one wrong-task job in the book task's env; the episode dict as ``run_expert_episode``'s,
    with ``anomaly_label`` and the anomaly's attrs (``t_anomaly`` -1 if the trajectories never part)."""
    from rcnf_gym.data.collect import run_expert_episode

    expert = wrong_task_expert(job)
    episode = run_expert_episode(env, expert, job)
    episode["anomaly_label"] = parting_labels(len(episode["actions"]), expert.t_part)
    last = dict(zip(episode["object_names"], episode["object_poses"][-1], strict=True))
    info = {"regions": env.unwrapped.region_boxes(), "object_poses": last}
    episode["attrs"].update(
        anomaly_type=WRONG_TASK,
        t_anomaly=int(expert.t_part),
        anomaly_params=wrong_task_params(job, expert, info),
    )
    return episode


def book_in_region(info: dict, where: str) -> bool:
    """Whether the book lies in ``where``'s compartment (LIBERO's ``In``; ``info`` as the env's)."""
    from rcnf_gym.experts.drawer import in_region

    return bool(in_region(info, "black_book_1", f"desk_caddy_1_{where}_contain_region"))

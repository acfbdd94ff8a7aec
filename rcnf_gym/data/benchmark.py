"""The LIBERO-Anomaly-10 benchmark: expert rollouts under each anomaly on held-out init states.

Gripper Open and Slippage run on all ten tasks, Spatial Misalignment on the book task towards each
of the three wrong compartments (and Misplace on the Fetch task), all on the ``test`` init states (40-49) with seeds from the
benchmark's own range (``split="val"``: the same on the validation init states 30-33); each task also gets as many normal (successful) episodes as it has
anomalous ones. Episodes whose anomaly never triggered are reported and left out.

>>> jobs = benchmark_jobs([5], episodes=2)
>>> sorted({j.anomaly for j in jobs}), len(jobs)
(['', 'gripper_open', 'slippage', 'spatial_misalignment'], 20)
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from rcnf_gym.data.collect import SEED_BASE, SPLITS, EpisodeJob, split_of
from rcnf_gym.envs.tasks import BOOK_TASK_INDEX, task_by_index
from rcnf_gym.wrappers.misplacement import COMPARTMENTS

EVERY_TASK_ANOMALIES = ("gripper_open", "slippage")


def task_anomalies(task: int) -> list[tuple[str, tuple]]:
    """The (anomaly, kwargs) variants a task's benchmark runs: Gripper Open and Slippage everywhere,
    Spatial Misalignment per wrong compartment on the book task, Misplace on Fetch.

    >>> [a for a, _ in task_anomalies(13)]
    ['gripper_open', 'slippage', 'misplace']
    """
    variants: list[tuple[str, tuple]] = [(a, ()) for a in EVERY_TASK_ANOMALIES]
    if task == BOOK_TASK_INDEX:
        variants += [("spatial_misalignment", (("compartment", c),)) for c in COMPARTMENTS]
    if task_by_index(task).family == "fetch":
        variants.append(("misplace", ()))
    return variants


BENCHMARK_SPLITS = ("test", "val")
LIBERO_ANOMALY_10 = "LIBERO-Anomaly-10"
"""the ``benchmark`` attribute of a ``build-benchmark`` file"""


def benchmark_jobs(tasks: Iterable[int], episodes: int = 10, split: str = "test") -> list[EpisodeJob]:
    """``episodes`` rollouts per (task, anomaly [, compartment]) and as many normal ones per task.

    ``split="test"`` is LIBERO-Anomaly-10 itself (init states 40-49). ``split="val"`` makes the same
    anomalies on the validation init states (30-33), with seeds of their own, for choosing
    hyper-parameters without looking at the test episodes:

    >>> sorted({j.init_state_id for j in benchmark_jobs([5], 2, split="val")})
    [30, 31, 32, 33]
    >>> benchmark_jobs([5], 1, split="val")[0].seed != benchmark_jobs([5], 1)[0].seed
    True
    """
    if episodes < 1:
        raise ValueError(f"episodes={episodes}; expected at least 1 per task and anomaly")
    if split not in BENCHMARK_SPLITS:
        raise ValueError(
            f"split={split!r}; expected one of {list(BENCHMARK_SPLITS)} (the other init states train and calibrate)"
        )
    pool = SPLITS[split]
    seed_base = SEED_BASE["benchmark" if split == "test" else f"benchmark_{split}"]
    jobs: list[EpisodeJob] = []
    for task in tasks:
        variants = task_anomalies(task)
        counter = 0
        for anomaly, kwargs in variants + [("", ())] * len(variants):
            for _ in range(episodes):
                seed = seed_base + task * 10_000 + counter
                jobs.append(EpisodeJob(task, pool[counter % len(pool)], seed, anomaly, kwargs))
                counter += 1
    return jobs


def jobs_split(jobs: Iterable[EpisodeJob], expected: str | None = None) -> str:
    """The split every job's init state is from, for naming a job list's results.

    A mix of splits is named as such (``"mixed (test, val)"``). ``expected`` (a caller's claim)
    must match what the jobs say, else ``ValueError``:

    >>> jobs_split(benchmark_jobs([5], 1, split="val"))
    'val'
    >>> jobs_split(benchmark_jobs([5], 1) + benchmark_jobs([5], 1, split="val"))
    'mixed (test, val)'
    """
    found = sorted({split_of(j.init_state_id) for j in jobs})
    if not found:
        raise ValueError("no jobs: expected at least one EpisodeJob")
    name = found[0] if len(found) == 1 else f"mixed ({', '.join(found)})"
    if expected is not None and expected != name:
        raise ValueError(f"split={expected!r}, but the jobs' init states are from the {name!r} split")
    return name


def benchmark_kind(path: str | Path) -> str:
    """What a benchmark file holds (its ``benchmark`` attribute): :data:`LIBERO_ANOMALY_10` or
    :data:`~rcnf_gym.data.wrong_task.WRONG_TASK_BENCHMARK`."""
    import h5py

    with h5py.File(path, "r") as f:
        return str(f.attrs.get("benchmark", LIBERO_ANOMALY_10))


def benchmark_split(path: str | Path) -> str:
    """The split a benchmark file was built on (``build-benchmark --split``; older files: test)."""
    import h5py

    with h5py.File(path, "r") as f:
        return str(f.attrs.get("benchmark_split", "test"))

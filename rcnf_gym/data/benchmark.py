"""The LIBERO-Anomaly-10 benchmark: expert rollouts under each anomaly on held-out init states.

Gripper Open and Slippage run on all ten tasks, Spatial Misalignment on the book task towards each
of the three wrong compartments (and Misplace on the Fetch task), all on the ``test`` init states (40-49) with seeds from the
benchmark's own range (``split="val"``: the same on the validation init states 30-33); each task also gets as many normal (successful) episodes as it has
anomalous ones. Episodes whose anomaly never triggered, or whose outcome check failed, are
reported and left out. ``suite="extended"`` adds the families of :data:`EXTENDED_ANOMALIES`.

>>> jobs = benchmark_jobs([5], episodes=2)
>>> sorted({j.anomaly for j in jobs}), len(jobs)
(['', 'gripper_open', 'slippage', 'spatial_misalignment'], 20)
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

from rcnf_gym.anomalies import COMPARTMENTS
from rcnf_gym.data.collect import SEED_BASE, SPLITS, EpisodeJob, split_of
from rcnf_gym.envs.tasks import BOOK_TASK_INDEX, task_by_index

EVERY_TASK_ANOMALIES = ("gripper_open", "slippage")
EXTENDED_ANOMALIES = ("freeze", "push", "relocate", "fixture_change")
"""the families ``--suite extended`` adds, each on every task where it applies"""
SUITES = ("paper", "extended")
EXTENDED_SEED_OFFSET = 5_000  # the extended families' jobs, so the paper suite's keep their seeds


def task_anomalies(task: int, suite: str = "paper") -> list[tuple[str, tuple]]:
    """The (anomaly, kwargs) variants a task's benchmark runs.

    ``paper``: Gripper Open and Slippage everywhere, Spatial Misalignment per wrong compartment on
    the book task, Misplace on Fetch. ``extended``: those, then :data:`EXTENDED_ANOMALIES` on every
    task where they apply (``Anomaly.applies_to``).

    >>> [a for a, _ in task_anomalies(13)]
    ['gripper_open', 'slippage', 'misplace']
    """
    if suite not in SUITES:
        raise ValueError(f"suite={suite!r}; expected one of {list(SUITES)}")
    variants: list[tuple[str, tuple]] = [(a, ()) for a in EVERY_TASK_ANOMALIES]
    if task == BOOK_TASK_INDEX:
        variants += [("spatial_misalignment", (("compartment", c),)) for c in COMPARTMENTS]
    if task_by_index(task).family == "fetch":
        variants.append(("misplace", ()))
    if suite == "extended":
        variants += [(a, ()) for a in EXTENDED_ANOMALIES if anomaly_applies(a, task)]
    return variants


def anomaly_applies(anomaly: str, task: int) -> bool:
    """Whether the anomaly of a name or ``"module:Class"`` path can happen on a task index."""
    from rcnf_gym.anomalies import anomaly_class

    return anomaly_class(anomaly).applies_to(task_by_index(task))


def named_variants(task: int, anomalies: Sequence[str]) -> list[tuple[str, tuple]]:
    """The variants of the anomalies named (registered names or ``"module:Class"`` paths) that apply
    to ``task``; Spatial Misalignment split per compartment as in the paper suite.

    >>> named_variants(13, ["slippage", "spatial_misalignment"])
    [('slippage', ())]
    """
    from rcnf_gym.anomalies import anomaly_class, anomaly_spec

    out: list[tuple[str, tuple]] = []
    for name in anomalies:
        spec = anomaly_spec(name)
        if not anomaly_class(spec).applies_to(task_by_index(task)):
            continue
        if spec == "spatial_misalignment":
            out += [(spec, (("compartment", c),)) for c in COMPARTMENTS]
        else:
            out.append((spec, ()))
    return out


BENCHMARK_SPLITS = ("test", "val")
LIBERO_ANOMALY_10 = "LIBERO-Anomaly-10"
"""the ``benchmark`` attribute of a ``build-benchmark`` file"""


def benchmark_jobs(
    tasks: Iterable[int],
    episodes: int = 10,
    split: str = "test",
    suite: str = "paper",
    anomalies: Sequence[str] | None = None,
) -> list[EpisodeJob]:
    """``episodes`` rollouts per (task, anomaly [, compartment]) and as many normal ones per task.

    ``suite``: which anomalies (:func:`task_anomalies`); the extended suite's own jobs have seeds of
    their own, so its file holds the paper suite's episodes and more. Its families add no normal
    episodes: each task's normal episodes of the paper suite are their negatives too. ``anomalies``: instead, these
    (names or ``"module:Class"`` paths), each on the tasks where it applies; one that applies to
    none of ``tasks`` is a ``ValueError`` naming the tasks it applies to.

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
    tasks = list(tasks)
    if anomalies is not None:
        _check_named(tasks, anomalies)
    jobs: list[EpisodeJob] = []
    for task in tasks:
        if anomalies is not None:
            groups = [named_variants(task, anomalies)]
        else:
            paper = task_anomalies(task)
            groups = [paper, task_anomalies(task, suite)[len(paper) :]]
        for offset, variants in zip((0, EXTENDED_SEED_OFFSET), groups, strict=False):
            counter = offset
            normals = len(variants) if offset == 0 else 0  # the paper suite's normals serve both
            for anomaly, kwargs in variants + [("", ())] * normals:
                for _ in range(episodes):
                    seed = seed_base + task * 10_000 + counter
                    jobs.append(EpisodeJob(task, pool[counter % len(pool)], seed, anomaly, kwargs))
                    counter += 1
    return jobs


def _check_named(tasks: Sequence[int], anomalies: Sequence[str]) -> None:
    from rcnf_gym.anomalies import anomaly_class
    from rcnf_gym.envs.tasks import INDEXED_TASKS

    if not anomalies:
        raise ValueError("anomalies=[]; expected at least one anomaly name or 'module:Class' path")
    for name in anomalies:
        cls = anomaly_class(name)
        if not any(cls.applies_to(task_by_index(t)) for t in tasks):
            fits = [t.index for t in INDEXED_TASKS if cls.applies_to(t)]
            raise ValueError(
                f"anomaly {name!r} applies to none of the tasks {list(tasks)}; it applies to task indices {fits}"
            )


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


def benchmark_suite(path: str | Path) -> str:
    """The suite a benchmark file was built with (``paper``, ``extended``, or the ``--anomalies``
    named, comma-separated; older files: paper)."""
    import h5py

    with h5py.File(path, "r") as f:
        return str(f.attrs.get("benchmark_suite", "paper"))


def benchmark_split(path: str | Path) -> str:
    """The split a benchmark file was built on (``build-benchmark --split``; older files: test)."""
    import h5py

    with h5py.File(path, "r") as f:
        return str(f.attrs.get("benchmark_split", "test"))

"""Collection jobs: the splits by init-state id, one episode as a job, and the job lists.

Splits are by LIBERO init-state id (:data:`SPLITS`): demonstrations use ids 0-39, the benchmark's
held-out test episodes ids 40-49, with seeds from disjoint ranges (:data:`SEED_BASE`). An
:class:`EpisodeJob` is ``(task, init state, seed[, anomaly])``; its :attr:`~EpisodeJob.name` is the
episode's name in the file, which is how a rerun knows what is done.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from rcnf_gym.data.episodes import episode_name
from rcnf_gym.envs.suites import SUITES, suite_task, suite_tasks
from rcnf_gym.envs.tasks import ALL_TASKS, FETCH_TASKS, LIBERO10_TASKS, resolve_task, task_by_index

SPLITS: dict[str, list[int]] = {
    "train": list(range(0, 30)),
    "val": list(range(30, 34)),
    "calib1": list(range(34, 37)),
    "calib2": list(range(37, 40)),
    "test": list(range(40, 50)),
}
DEMO_SPLITS = ("train", "val", "calib1", "calib2")
SEED_BASE = {
    "demo": 0,
    "benchmark": 5_000_000,
    "benchmark_val": 6_000_000,
    "wrong_task": 7_000_000,
    "policy": 8_000_000,
    "policy_val": 8_200_000,
    "policy_calib": 8_400_000,
}


def split_of(init_state_id: int) -> str:
    """The split an init-state id belongs to.

    >>> split_of(3), split_of(35), split_of(45)
    ('train', 'calib1', 'test')
    """
    for name, ids in SPLITS.items():
        if init_state_id in ids:
            return name
    raise ValueError(f"init_state_id={init_state_id} is in no split; expected 0-49")


@dataclass(frozen=True)
class EpisodeJob:
    """One episode to roll out; with ``anomaly`` (and its kwargs as sorted pairs) under that anomaly."""

    task_index: int
    init_state_id: int
    seed: int
    anomaly: str = ""
    anomaly_kwargs: tuple[tuple[str, Any], ...] = ()

    @property
    def name(self) -> str:
        tag = "".join(f"_{v}" for _, v in self.anomaly_kwargs)
        anomaly = self.anomaly.rpartition(":")[2]  # a "module:Class" path: its class name
        return episode_name(
            self.task_index, self.init_state_id, self.seed, f"_{anomaly}{tag}" if anomaly else ""
        )


def parse_tasks(spec: str | Sequence[str]) -> list[int]:
    """``"all"`` (the ten LIBERO-10 tasks), ``"all+variants"``, ``"fetch"`` (Fetch pick-and-place), a
    suite name (all its tasks), ``SUITE:K``, or indices/names/prompts, comma-separated.

    Indices are those of :func:`~rcnf_gym.envs.tasks.task_by_index`: 0-9 for LIBERO-10, 10-12 for
    the book task's variants, 13 for Fetch, 100 on for LIBERO's suites.

    >>> parse_tasks("5,10"), parse_tasks("all")[-1], len(parse_tasks("all+variants")), parse_tasks("fetch")
    ([5, 10], 9, 13, [13])
    >>> parse_tasks("libero_spatial:3,104"), len(parse_tasks("libero_object"))
    ([103, 104], 10)
    """
    items = [spec] if isinstance(spec, str) else list(spec)
    out: list[int] = []
    for item in items:
        for part in str(item).split(","):
            part = part.strip()
            if part == "all":
                out += [t.index for t in LIBERO10_TASKS]
            elif part == "all+variants":
                out += [t.index for t in ALL_TASKS]
            elif part == "fetch":
                out += [t.index for t in FETCH_TASKS]
            elif part.isdigit():
                out.append(task_by_index(int(part)).index)
            elif part in SUITES:
                out += [t.index for t in suite_tasks(part)]
            elif part.partition(":")[0] in SUITES and part.partition(":")[2].isdigit():
                suite, _, k = part.partition(":")
                out.append(suite_task(suite, int(k)).index)
            elif part:
                out.append(resolve_task(part).index)
    return list(dict.fromkeys(out))


def demo_jobs(tasks: Iterable[int], episodes: int, splits: Sequence[str] = tuple(SPLITS)) -> list[EpisodeJob]:
    """``episodes`` jobs per task, cycling through the init states of ``splits``, distinct seeds.

    By default all 50 init states in order, so ``episodes=50`` runs each once: the ``test`` ones
    (40-49) are the expert's reference rollouts on the benchmark's init states (with other seeds
    than the benchmark's); training and calibration read only :data:`DEMO_SPLITS`.

    The seed is ``task * 10_000 + 100 * round + init_state_id`` (``round``: how many times the
    cycle has passed that init state), so a job is the same job whatever ``splits`` it came from:
    collecting more calibration episodes into an existing file adds rounds, never repeats one.

    >>> [(j.init_state_id, j.seed) for j in demo_jobs([5], 3)]
    [(0, 50000), (1, 50001), (2, 50002)]
    >>> [(j.init_state_id, j.seed) for j in demo_jobs([5], 4, splits=["calib1"])]
    [(34, 50034), (35, 50035), (36, 50036), (34, 50134)]
    """
    unknown = [s for s in splits if s not in SPLITS]
    if unknown or not splits:
        raise ValueError(f"splits={list(splits)!r}; expected a non-empty subset of {list(SPLITS)}")
    pool = [i for s in splits for i in SPLITS[s]]
    if episodes < 1 or episodes > 100 * len(pool):
        raise ValueError(f"episodes={episodes}; expected 1 to {100 * len(pool)} per task for these splits")
    return [
        EpisodeJob(
            task,
            pool[k % len(pool)],
            SEED_BASE["demo"] + task * 10_000 + 100 * (k // len(pool)) + pool[k % len(pool)],
        )
        for task in tasks
        for k in range(episodes)
    ]

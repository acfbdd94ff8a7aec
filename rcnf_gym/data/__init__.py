"""Demonstrations and benchmark rollouts: collecting them, their files, and windows for training.

The names most code needs, importable from here (``from rcnf_gym.data import collect, demo_jobs``):

- collecting: :func:`collect` (jobs into a resumable file), :class:`EpisodeJob`, :func:`demo_jobs`,
  :func:`benchmark_jobs`, :func:`parse_tasks`, :func:`split_of`, :data:`SPLITS`, :data:`DEMO_SPLITS`;
- benchmark files: :func:`benchmark_kind`, :func:`benchmark_split`, :func:`benchmark_suite`, :data:`SUITES`;
- reading and writing files: :func:`iter_episodes`, :func:`episode_index`, :func:`file_attrs`,
  :func:`read_episode`, :func:`write_episode_file`, :func:`check_append_compatible`;
- statistics: :func:`file_report`, :func:`success_rows`, :func:`benchmark_rows`, :func:`verification_rates`;
- training windows: :class:`ArrayWindowDataset`, :class:`HDF5WindowDataset`, :func:`open_window_splits`,
  :func:`iter_batches`.

Only :func:`collect` is imported with the package (so that ``rcnf_gym.data.collect`` is the function,
as ``rcnf_gym.eval.evaluate`` is; the module stays ``importlib.import_module("rcnf_gym.data.collect")``
and ``from rcnf_gym.data.collect import ...`` works as before); the rest loads on first use, and
nothing here imports torch, h5py or a simulator.

>>> import rcnf_gym.data as data
>>> data.collect.__module__, data.split_of(45), data.EpisodeJob is data.demo_jobs([5], 1)[0].__class__
('rcnf_gym.data.collect', 'test', True)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rcnf_gym._lazy import lazy_exports
from rcnf_gym.data.collect import collect

if TYPE_CHECKING:
    from rcnf_gym.data.benchmark import (
        SUITES,
        benchmark_jobs,
        benchmark_kind,
        benchmark_split,
        benchmark_suite,
    )
    from rcnf_gym.data.demos import HDF5WindowDataset, open_window_splits
    from rcnf_gym.data.episodes import (
        check_append_compatible,
        episode_index,
        file_attrs,
        iter_episodes,
        read_episode,
        write_episode_file,
    )
    from rcnf_gym.data.jobs import DEMO_SPLITS, SPLITS, EpisodeJob, demo_jobs, parse_tasks, split_of
    from rcnf_gym.data.stats import benchmark_rows, file_report, success_rows
    from rcnf_gym.data.verification import verification_rates
    from rcnf_gym.data.windows import ArrayWindowDataset, iter_batches

_LAZY: dict[str, str] = {
    **dict.fromkeys(("DEMO_SPLITS", "SPLITS", "EpisodeJob", "demo_jobs", "parse_tasks", "split_of"), "jobs"),
    **dict.fromkeys(
        ("SUITES", "benchmark_jobs", "benchmark_kind", "benchmark_split", "benchmark_suite"), "benchmark"
    ),
    **dict.fromkeys(
        (
            "check_append_compatible",
            "episode_index",
            "file_attrs",
            "iter_episodes",
            "read_episode",
            "write_episode_file",
        ),
        "episodes",
    ),
    **dict.fromkeys(("benchmark_rows", "file_report", "success_rows"), "stats"),
    "verification_rates": "verification",
    **dict.fromkeys(("ArrayWindowDataset", "iter_batches"), "windows"),
    **dict.fromkeys(("HDF5WindowDataset", "open_window_splits"), "demos"),
}

__all__ = [
    "collect",
    "DEMO_SPLITS",
    "SPLITS",
    "SUITES",
    "ArrayWindowDataset",
    "EpisodeJob",
    "HDF5WindowDataset",
    "benchmark_jobs",
    "benchmark_kind",
    "benchmark_rows",
    "benchmark_split",
    "benchmark_suite",
    "check_append_compatible",
    "demo_jobs",
    "episode_index",
    "file_attrs",
    "file_report",
    "iter_batches",
    "iter_episodes",
    "open_window_splits",
    "parse_tasks",
    "read_episode",
    "split_of",
    "success_rows",
    "verification_rates",
    "write_episode_file",
]


__getattr__, __dir__ = lazy_exports("rcnf_gym.data", _LAZY, globals())

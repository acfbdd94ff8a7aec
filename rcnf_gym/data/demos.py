"""Sliding windows of T frames read lazily from an episode file, and its train/val/calib splits.

>>> splits = open_window_splits("data/libero10_demos.h5", window=12, stride=1)  # doctest: +SKIP
>>> len(splits["train"]), splits["train"][0]["points"].shape  # doctest: +SKIP
(41234, (12, 64, 2))
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rcnf_gym.data.episodes import episode_index, open_episode_file
from rcnf_gym.data.windows import DEFAULT_WINDOW
from rcnf_gym.monitoring import window_frames

WINDOW_KEYS = ("points", "robot_state")


class HDF5WindowDataset:
    """Windows ending at frames ``window-1, window-1+stride, ...`` of each selected episode.

    Only the episode attributes are read up front; an episode's arrays are read the first time
    one of its windows is asked for, then kept (a few hundred KB an episode). ``pad_start``
    also yields the windows that end before frame ``window-1``, padded with frame 0 (what a monitor
    sees early in an episode: :func:`~rcnf_gym.monitoring.window_frames`). ``extra_keys`` adds per-frame arrays (e.g. ``anomaly_label``) at
    the window's last frame.
    """

    def __init__(
        self,
        path: str | Path,
        window: int = DEFAULT_WINDOW,
        stride: int = 1,
        splits: Sequence[str] | None = None,
        tasks: Sequence[str] | None = None,
        episodes: Sequence[str] | None = None,
        pad_start: bool = False,
        extra_keys: Sequence[str] = (),
    ) -> None:
        if window < 1 or stride < 1:
            raise ValueError(f"window and stride must be >= 1; got window={window}, stride={stride}")
        self.path, self.window, self.stride, self.extra_keys = Path(path), window, stride, tuple(extra_keys)
        index = episode_index(self.path)
        chosen = [
            name
            for name, attrs in index.items()
            if (splits is None or attrs.get("split") in splits)
            and (tasks is None or attrs.get("task_name") in tasks)
            and (episodes is None or name in episodes)
        ]
        self.episode_names = chosen
        self.episode_attrs = {n: index[n] for n in chosen}
        self.tasks = list(dict.fromkeys(tasks or sorted({index[n]["task_name"] for n in chosen})))
        self.prompts = {index[n]["task_name"]: index[n]["prompt"] for n in chosen}
        rows = []
        for k, name in enumerate(chosen):
            length = int(index[name]["length"])
            first = 0 if pad_start else window - 1
            ends = np.arange(first, length, stride)
            rows.append(np.stack([np.full(len(ends), k), ends], axis=1))
        self.rows = np.concatenate(rows) if rows else np.zeros((0, 2), np.int64)
        self._cache: dict[int, dict[str, np.ndarray]] = {}
        self._file = None

    def __len__(self) -> int:
        return len(self.rows)

    def __getstate__(self) -> dict[str, Any]:  # picklable for worker processes: no open handle
        state = dict(self.__dict__)
        state["_file"], state["_cache"] = None, {}
        return state

    def _episode(self, k: int) -> dict[str, np.ndarray]:
        if k not in self._cache:
            if self._file is None:
                self._file = open_episode_file(self.path)
            group = self._file["episodes"][self.episode_names[k]]
            self._cache[k] = {key: group[key][()] for key in (*WINDOW_KEYS, *self.extra_keys)}
        return self._cache[k]

    def __getitem__(self, i: int) -> dict[str, Any]:
        if not -len(self) <= i < len(self):
            raise IndexError(f"window index {i} out of range for {len(self)} windows")
        k, end = (int(v) for v in self.rows[i])
        frames = window_frames(end, self.window)
        ep = self._episode(k)
        name = self.episode_names[k]
        item = {
            "points": ep["points"][frames].astype(np.float32),
            "robot_state": ep["robot_state"][frames].astype(np.float32),
            "task": self.episode_attrs[name]["task_name"],
            "episode": k,
            "t": end,
        }
        for key in self.extra_keys:
            item[key] = ep[key][end]
        return item

    def get_batch(self, indices) -> dict[str, Any]:
        """A window batch (see :mod:`rcnf_gym.data.windows`) for ``indices``."""
        from rcnf_gym.data.windows import collate

        items = [self[int(i)] for i in indices]
        batch = collate(items)
        for key in self.extra_keys:
            batch[key] = np.asarray([w[key] for w in items])
        return batch

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def open_window_splits(
    path: str | Path,
    window: int = DEFAULT_WINDOW,
    stride: int = 1,
    tasks: Sequence[str] | None = None,
    pad_start: bool = False,
) -> dict[str, HDF5WindowDataset]:
    """The ``train``, ``val``, ``calib1`` and ``calib2`` windows of a demonstrations file.

    Splits are by init-state id (recorded in each episode), so no two splits share an episode;
    the ``test`` split (the benchmark's init states) is never among them. ``tasks`` (task names)
    keeps only those tasks; by default every task in the file. ``pad_start``: windows end at every
    frame from the first on, padded as a monitor pads them (see :class:`HDF5WindowDataset`).
    """
    from rcnf_gym.data.collect import DEMO_SPLITS

    if tasks is not None:
        present = {a.get("task_name") for a in episode_index(path).values()}
        missing = [t for t in tasks if t not in present]
        if missing:
            raise ValueError(f"{str(path)!r} has no episodes of tasks {missing}; it has {sorted(present)}")
    out = {
        name: HDF5WindowDataset(path, window, stride, splits=[name], tasks=tasks, pad_start=pad_start)
        for name in DEMO_SPLITS
    }
    empty = [name for name, ds in out.items() if len(ds) == 0]
    if "train" in empty:
        raise ValueError(f"{str(path)!r} has no training windows (split 'train' is empty)")
    return out

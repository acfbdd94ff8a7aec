"""The window contract: what detectors train on and score.

A *window* is the last ``T`` frames of an episode, ending at frame ``t``:

- ``points``: ``(T, N, 2)`` image coordinates of the task's object points, normalised to [-1, 1];
- ``robot_state``: ``(T, 16)`` = joint pos 7, gripper qpos 2, eef pos 3, eef quat 4 (xyzw);
- ``task``: the task key (LIBERO task name), a string;
- ``episode``: the episode id (int) and ``t``: the frame index of the window's last frame (int).

A *window batch* is a Mapping with ``points`` ``(B, T, N, 2)``, ``robot_state`` ``(B, T, 16)``
(NumPy or torch) and ``task`` (a sequence of ``B`` strings). Any object with ``len()``, ``[i]`` and a
``tasks`` attribute is a :class:`WindowDataset`; :class:`ArrayWindowDataset` holds windows in memory.

>>> import numpy as np
>>> ds = ArrayWindowDataset(np.zeros((3, 12, 64, 2)), np.zeros((3, 12, 16)), ["a", "b", "a"])
>>> len(ds), ds.tasks, ds[1]["task"]
(3, ['a', 'b'], 'b')
>>> to_batch(ds, [0, 2])["points"].shape
(2, 12, 64, 2)
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from rcnf_gym.constants import NUM_POINTS, WINDOW
from rcnf_gym.monitoring import window_frames

ROBOT_STATE_DIM = 16
"""joint pos 7 + gripper qpos 2 + eef pos 3 + eef quat 4 (xyzw)."""
DEFAULT_WINDOW = WINDOW  # one definition each, in rcnf_gym.constants
DEFAULT_NUM_POINTS = NUM_POINTS


@runtime_checkable
class WindowDataset(Protocol):
    """Any indexable collection of windows; ``[i]`` gives one window dict (see module docs)."""

    tasks: list[str]

    def __len__(self) -> int: ...

    def __getitem__(self, i: int) -> dict[str, Any]: ...


class ArrayWindowDataset:
    """Windows held in NumPy arrays: ``points (M,T,N,2)``, ``robot_state (M,T,16)``, ``task`` (M strings).

    ``episode`` and ``t`` default to ``0..M-1`` and ``T-1``; ``tasks`` defaults to the task keys in
    order of first appearance; ``prompts`` maps task key -> language prompt (optional).
    """

    def __init__(
        self,
        points: Any,
        robot_state: Any,
        task: Sequence[str],
        episode: Any = None,
        t: Any = None,
        tasks: Sequence[str] | None = None,
        prompts: Mapping[str, str] | None = None,
    ) -> None:
        self.points = np.asarray(points, dtype=np.float32)
        self.robot_state = np.asarray(robot_state, dtype=np.float32)
        self.task = [str(k) for k in task]
        m = len(self.task)
        if self.points.ndim != 4 or self.points.shape[0] != m or self.points.shape[-1] != 2:
            raise ValueError(f"points must have shape (M={m}, T, N, 2); got {self.points.shape}")
        T = self.points.shape[1]
        if self.robot_state.shape != (m, T, ROBOT_STATE_DIM):
            raise ValueError(
                f"robot_state must have shape (M={m}, T={T}, {ROBOT_STATE_DIM}); got {self.robot_state.shape}"
            )
        self.episode = np.arange(m) if episode is None else np.asarray(episode, dtype=np.int64)
        self.t = np.full(m, T - 1) if t is None else np.asarray(t, dtype=np.int64)
        for name, arr in (("episode", self.episode), ("t", self.t)):
            if arr.shape != (m,):
                raise ValueError(f"{name} must have shape ({m},); got {arr.shape}")
        self.tasks = list(dict.fromkeys(self.task)) if tasks is None else list(tasks)
        unknown = sorted(set(self.task) - set(self.tasks))
        if unknown:
            raise ValueError(f"windows use tasks {unknown} that are not in tasks={self.tasks}")
        self.prompts = dict(prompts or {})

    def __len__(self) -> int:
        return len(self.task)

    def __getitem__(self, i: int) -> dict[str, Any]:
        if not -len(self) <= i < len(self):
            raise IndexError(f"window index {i} out of range for {len(self)} windows")
        return {
            "points": self.points[i],
            "robot_state": self.robot_state[i],
            "task": self.task[i],
            "episode": int(self.episode[i]),
            "t": int(self.t[i]),
        }

    def get_batch(self, indices: Sequence[int] | np.ndarray) -> dict[str, Any]:
        """Fast path of :func:`to_batch`: slice the arrays instead of stacking single windows."""
        idx = np.asarray(indices, dtype=np.int64)
        return {
            "points": self.points[idx],
            "robot_state": self.robot_state[idx],
            "task": [self.task[i] for i in idx],
            "episode": self.episode[idx],
            "t": self.t[idx],
        }

    @classmethod
    def from_episodes(
        cls,
        episodes: Iterable[Mapping[str, Any]],
        window: int = DEFAULT_WINDOW,
        stride: int = 1,
        pad_start: bool = False,
        prompts: Mapping[str, str] | None = None,
    ) -> ArrayWindowDataset:
        """Cut sliding windows out of whole episodes.

        Each episode is a mapping with ``points (L,N,2)``, ``robot_state (L,16)``, ``task`` and optionally
        ``episode`` (id; defaults to its position). Windows end at frames ``window-1, window-1+stride, ...``;
        with ``pad_start`` they end at ``0, stride, ...`` and frames before 0 repeat frame 0 (what a
        monitor sees at the start of an episode: :func:`~rcnf_gym.monitoring.window_frames`).
        """
        if window < 1 or stride < 1:
            raise ValueError(f"window and stride must be >= 1; got window={window}, stride={stride}")
        pts, rs, task, ep, ts = [], [], [], [], []
        for k, e in enumerate(episodes):
            p = np.asarray(e["points"], dtype=np.float32)
            s = np.asarray(e["robot_state"], dtype=np.float32)
            if p.ndim != 3 or s.ndim != 2 or len(p) != len(s):
                raise ValueError(
                    f"episode {k}: points (L,N,2) and robot_state (L,16) must share L; got {p.shape}, {s.shape}"
                )
            first = 0 if pad_start else window - 1
            ends = np.arange(first, len(p), stride)
            if len(ends) == 0:
                continue
            frames = window_frames(ends, window)
            pts.append(p[frames])
            rs.append(s[frames])
            task += [str(e["task"])] * len(ends)
            ep.append(np.full(len(ends), int(e.get("episode", k))))
            ts.append(ends)
        if not task:
            raise ValueError(f"no episode is long enough for a window of {window} frames")
        return cls(
            np.concatenate(pts),
            np.concatenate(rs),
            task,
            np.concatenate(ep),
            np.concatenate(ts),
            prompts=prompts,
        )


def collate(items: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Stack single windows (dicts from ``dataset[i]``) into one window batch of NumPy arrays."""
    if not items:
        raise ValueError("cannot collate an empty list of windows")
    out: dict[str, Any] = {
        "points": np.stack([np.asarray(w["points"]) for w in items]),
        "robot_state": np.stack([np.asarray(w["robot_state"]) for w in items]),
        "task": [str(w["task"]) for w in items],
    }
    for key in ("episode", "t"):
        if all(key in w for w in items):
            out[key] = np.asarray([int(w[key]) for w in items], dtype=np.int64)
    return out


def to_batch(dataset: WindowDataset, indices: Sequence[int] | np.ndarray) -> dict[str, Any]:
    """The window batch of ``dataset`` at ``indices`` (uses ``dataset.get_batch`` when it has one)."""
    get_batch = getattr(dataset, "get_batch", None)
    if get_batch is not None:
        return get_batch(indices)
    return collate([dataset[int(i)] for i in indices])


def iter_batches(dataset: WindowDataset, batch_size: int) -> Iterable[dict[str, Any]]:
    """All windows of ``dataset`` in order, as window batches of at most ``batch_size``."""
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1; got {batch_size}")
    for start in range(0, len(dataset), batch_size):
        yield to_batch(dataset, np.arange(start, min(start + batch_size, len(dataset))))


def is_torch(x: Any) -> bool:
    return type(x).__module__.split(".")[0] == "torch"


def _all_finite(x: Any) -> bool:
    if is_torch(x):
        import torch

        return bool(torch.isfinite(x).all())
    return bool(np.isfinite(np.asarray(x, dtype=np.float64)).all())


def check_batch(batch: Mapping[str, Any], window: int | None = None, num_points: int | None = None) -> int:
    """Check a window batch against the contract and return its size ``B``.

    Raises ``ValueError`` naming the bad key, the shape or value found, and what was expected.
    ``window``/``num_points`` pin ``T``/``N`` when the caller (a trained detector) needs them fixed.
    """
    if not isinstance(batch, Mapping):
        raise TypeError(f"a window batch must be a Mapping with points/robot_state/task; got {type(batch)}")
    missing = [k for k in ("points", "robot_state", "task") if k not in batch]
    if missing:
        raise ValueError(f"window batch lacks {missing}; it needs 'points', 'robot_state' and 'task'")
    pts, rs, task = batch["points"], batch["robot_state"], batch["task"]
    if not hasattr(pts, "shape"):
        pts = np.asarray(pts, dtype=np.float64)
    if not hasattr(rs, "shape"):
        rs = np.asarray(rs, dtype=np.float64)
    T = window if window is not None else "T"
    N = num_points if num_points is not None else "N"
    ps = tuple(pts.shape)
    bad_pts = len(ps) != 4 or ps[-1] != 2
    bad_pts = (
        bad_pts
        or (window is not None and ps[1] != window)
        or (num_points is not None and ps[2] != num_points)
    )
    if bad_pts:
        hint = " (a single window? add a batch dimension)" if len(ps) == 3 else ""
        raise ValueError(f"points must have shape (B, T={T}, N={N}, 2); got {ps}{hint}")
    B = ps[0]
    if B == 0:  # a detector has nothing to score; say so rather than fail deep in its model
        from rcnf_gym.errors import BadValueError

        raise BadValueError(
            "window batch", f"0 windows (points of shape {ps})", "at least one window (B >= 1)"
        )
    if tuple(rs.shape) != (B, ps[1], ROBOT_STATE_DIM):
        raise ValueError(
            f"robot_state must have shape (B={B}, T={ps[1]}, {ROBOT_STATE_DIM}); got {tuple(rs.shape)}"
        )
    if isinstance(task, str) or len(task) != B:
        got = repr(task) if isinstance(task, str) else f"{len(task)} items"
        raise ValueError(f"task must be a sequence of B={B} strings; got {got}")
    for name, arr in (("points", pts), ("robot_state", rs)):
        if not _all_finite(arr):
            a = np.asarray(arr.detach().cpu() if is_torch(arr) else arr, dtype=np.float64)
            where = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
            raise ValueError(f"{name} must be finite; found {a[where]} at index {where}")
    return B

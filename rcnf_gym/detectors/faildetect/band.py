"""FailDetect's own calibration: a one-sided, time-varying functional conformal band per task.

FailDetect (after Diquigiovanni et al., "The importance of being a band", with its ``Tfunc``
modulation) treats each successful calibration episode's score curve ``s(t)`` as one functional
sample. Split S1 gives the band's centre and shape, split S2 its width:

- ``mean(t)``: the mean of the S1 curves at episode time step ``t``;
- ``modulation(t)``: the largest ``|s(t) - mean(t)|`` among the S1 curves whose sup-deviation
  ``max_t |s(t) - mean(t)|`` is at most its ``ceil((n1+1)(1-alpha))``-th smallest value (all S1
  curves when n1 is too small for that rank);
- ``width``: the split-conformal ``(1-alpha)``-quantile (:func:`~rcnf_gym.detectors.calibration.conformal_quantile`)
  of the S2 nonconformity scores ``max_t (s(t) - mean(t)) / modulation(t)``;
- band: ``upper(t) = mean(t) + width * modulation(t)``; a normal episode stays under it at every step
  with probability at least ``1 - alpha`` (episodes exchangeable).

Where FailDetect's code leaves things open, rcnf-gym chooses (documented in the report too):

- ``t`` is the frame index of a window's last frame (``batch["t"]``); the band lives on the time steps
  reached by at least ``min_support`` (half) of the task's S1 episodes, so that its tail does not rest
  on one or two long episodes. Between and beyond those steps it is a step function: a window at
  ``t`` uses the last grid step ``<= t`` (the first one before the grid starts, the last one after it).
  Episodes have different lengths here (robomimic's have one fixed horizon).
- The sign of the one-sided S2 score is the textbook one (how far a curve rises above the mean);
  the official code's one-sided branch uses the opposite sign and ``np.quantile``; we use the
  finite-sample conformal rank, as the project's static thresholds do.
- ``modulation`` has a floor of ``1e-3 * std`` of the task's S1 scores (plus the original 1e-8), so one
  calibration episode gives a constant-width band instead of a division by zero.

>>> s1 = [(np.array([0, 1]), np.array([1.0, 2.0])), (np.array([0, 1]), np.array([3.0, 4.0])),
...       (np.array([0, 1]), np.array([2.0, 3.0]))]
>>> s2 = [(np.array([0, 1]), np.array([2.0, 5.0])), (np.array([0, 1]), np.array([3.0, 3.0])),
...       (np.array([0, 1]), np.array([1.0, 1.0]))]
>>> band = fit_band(s1, s2, alpha=0.5)   # mean (2, 3), modulation (1, 1); S2 scores 2, 1, -1 -> width 1
>>> band.upper.round(6).tolist(), band.level([0, 1, 7]).round(6).tolist()
([3.0, 4.0], [3.0, 4.0, 4.0])
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rcnf_gym.detectors.calibration import conformal_quantile

Trajectory = tuple[np.ndarray, np.ndarray]
"""One episode's window end frames ``t`` (increasing) and their scores."""


@dataclass
class FunctionalBand:
    """A band ``upper(t) = mean(t) + width * modulation(t)`` on the grid ``t`` (step function)."""

    t: np.ndarray
    mean: np.ndarray
    modulation: np.ndarray
    width: float

    @property
    def upper(self) -> np.ndarray:
        return self.mean + self.width * self.modulation

    def _index(self, t: Any) -> np.ndarray:
        idx = np.searchsorted(self.t, np.asarray(t, dtype=np.float64), side="right") - 1
        return np.clip(idx, 0, len(self.t) - 1)

    def level(self, t: Any) -> np.ndarray:
        """The band's upper level at episode time steps ``t`` (array-like of ints)."""
        return self.upper[self._index(t)]

    def to_dict(self) -> dict[str, Any]:
        return {
            "t": [int(v) for v in self.t],
            "mean": self.mean.tolist(),
            "modulation": self.modulation.tolist(),
            "width": float(self.width),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> FunctionalBand:
        return cls(
            np.asarray(d["t"], dtype=np.int64),
            np.asarray(d["mean"], dtype=np.float64),
            np.asarray(d["modulation"], dtype=np.float64),
            float(d["width"]),
        )


def group_trajectories(
    scores: Sequence[float] | np.ndarray,
    tasks: Sequence[str],
    episodes: Sequence[int] | np.ndarray,
    ts: Sequence[int] | np.ndarray,
) -> dict[str, list[Trajectory]]:
    """Per task, one ``(t, scores)`` curve per episode, sorted by ``t``; repeated (episode, t) raise."""
    scores, episodes, ts = (np.asarray(a) for a in (scores, episodes, ts))
    if not len(scores) == len(tasks) == len(episodes) == len(ts):
        raise ValueError(
            f"scores, tasks, episodes and t differ in length: {len(scores)}, {len(tasks)}, {len(episodes)}, {len(ts)}"
        )
    rows: dict[tuple[str, int], list[int]] = defaultdict(list)
    for i, (task, ep) in enumerate(zip(tasks, episodes, strict=True)):
        rows[(str(task), int(ep))].append(i)
    out: dict[str, list[Trajectory]] = defaultdict(list)
    for (task, ep), idx in sorted(rows.items()):
        t, s = ts[idx].astype(np.int64), scores[idx].astype(np.float64)
        order = np.argsort(t, kind="stable")
        t, s = t[order], s[order]
        if np.any(np.diff(t) == 0):
            raise ValueError(f"task {task!r}, episode {ep}: two windows end at the same frame t")
        out[task].append((t, s))
    return dict(out)


def fit_band(
    s1: Sequence[Trajectory], s2: Sequence[Trajectory], alpha: float = 0.05, min_support: float = 0.5
) -> FunctionalBand:
    """The one-sided functional conformal band of one task (see the module docs)."""
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1); got {alpha}")
    if not s1 or not s2:
        raise ValueError(f"a band needs episodes in both splits; got {len(s1)} in S1, {len(s2)} in S2")
    counts: dict[int, int] = defaultdict(int)
    for t, _ in s1:
        for v in t.tolist():
            counts[v] += 1
    need = max(1, math.ceil(min_support * len(s1)))
    grid = np.array(sorted(v for v, c in counts.items() if c >= need), dtype=np.int64)
    m = np.full((len(s1), len(grid)), np.nan)
    for k, (t, s) in enumerate(s1):
        pos = np.searchsorted(grid, t)
        ok = (pos < len(grid)) & (grid[np.minimum(pos, len(grid) - 1)] == t)
        m[k, pos[ok]] = s[ok]
    mean = np.nanmean(m, axis=0)
    dev = np.abs(m - mean)
    sup = np.nanmax(np.where(np.isnan(dev), -np.inf, dev), axis=1)  # per curve, over its own steps
    rank = math.ceil((len(s1) + 1) * (1 - alpha) - 1e-12)
    keep = np.ones(len(s1), bool) if rank > len(s1) else sup <= np.sort(sup)[rank - 1]
    every = np.nanmax(np.where(np.isnan(dev), -np.inf, dev), axis=0)
    kept = np.nanmax(np.where(np.isnan(dev[keep]), -np.inf, dev[keep]), axis=0)
    modulation = np.where(np.isfinite(kept), kept, every)
    spread = float(np.nanstd(m))
    modulation = np.maximum(modulation, 1e-3 * spread) + 1e-8
    band = FunctionalBand(grid, mean, modulation, 0.0)
    nonconformity = [
        float(np.max((s - mean[band._index(t)]) / modulation[band._index(t)])) for t, s in s2 if len(t)
    ]
    band.width = conformal_quantile(nonconformity, 1.0 - alpha)
    return band


def task_bands(
    s1: Mapping[str, Sequence[Trajectory]],
    s2: Mapping[str, Sequence[Trajectory]],
    alpha: float = 0.05,
    min_support: float = 0.5,
) -> dict[str, FunctionalBand]:
    """One band per task; every task needs episodes in both splits (a ``ValueError`` names the others)."""
    only1, only2 = sorted(set(s1) - set(s2)), sorted(set(s2) - set(s1))
    if only1 or only2:
        raise ValueError(f"each task needs episodes in both splits; only in S1: {only1}, only in S2: {only2}")
    return {task: fit_band(s1[task], s2[task], alpha, min_support) for task in sorted(s1)}

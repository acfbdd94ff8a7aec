"""Per-task static thresholds from two calibration splits of successful episodes.

The paper (Eq. 7, after FailDetect's split-conformal recipe) sets, for each task ``T``::

    Upper_T = mu_T + Q_{1-alpha}(D_T)

with ``mu_T`` the mean score of task ``T``'s windows in split S1 and ``D_T`` the deviations of split
S2 from ``mu_T``. The deviations are signed (the band is one-sided: only high scores are anomalous)
and the quantile is the split-conformal one, the ``ceil((n + 1)(1 - alpha))``-th smallest of the
``n`` deviations. Any detector can use it.

What counts as one deviation sets what ``alpha`` bounds:

- per episode (the default when windows carry their episode): ``D_i = max_t (score_i,t - mu_T)``
  over S2 episode ``i``, as FailDetect's conformal band does, so that a new *normal episode* raises
  an alarm anywhere with probability at most ``alpha``. This is the rate a runtime monitor is
  judged by (false alarms per normal episode); it needs ``ceil(1/alpha) - 1`` S2 episodes per task
  (19 for ``alpha = 0.05``), fewer fall back to the largest deviation with a warning;
- per window: every S2 window's ``score - mu_T``, so that a new normal *window* exceeds the
  threshold with probability at most ``alpha``; with ~300 frames an episode, nearly every normal
  episode then raises some alarm.

>>> conformal_quantile([1.0, 2.0, 3.0, 4.0], 0.5)  # ceil(5 * 0.5) = 3rd smallest
3.0
>>> # mu = 2; deviations -1, 0, 3; ceil(4 * 0.75) = 3rd smallest = 3
>>> task_thresholds([1.0, 3.0], ["a", "a"], [2.0, 5.0, 1.0], ["a", "a", "a"], alpha=0.25)
{'a': 5.0}
>>> # per episode: episode 0's largest deviation is 3, episode 1's is -1
>>> task_thresholds([1.0, 3.0], ["a", "a"], [2.0, 5.0, 1.0], ["a"] * 3, alpha=0.5, episodes_s2=[0, 0, 1])
{'a': 5.0}
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import numpy as np


def conformal_quantile(values: Sequence[float] | np.ndarray, level: float) -> float:
    """The ``ceil((n+1)·level)``-th smallest value (capped at the largest, with a warning if capped)."""
    v = np.sort(np.asarray(values, dtype=np.float64).ravel())
    if v.size == 0:
        raise ValueError("conformal_quantile needs at least one value")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1); got {level}")
    if not np.isfinite(v).all():
        raise ValueError(f"values must be finite; got {v[~np.isfinite(v)][:3]}")
    k = math.ceil((v.size + 1) * level - 1e-12)
    if k > v.size:
        warnings.warn(
            f"only {v.size} calibration values: the {level:.3f}-quantile needs at least "
            f"{math.ceil(level / (1 - level))}; using the largest value",
            stacklevel=2,
        )
        k = v.size
    return float(v[k - 1])


def task_thresholds(
    scores_s1: Sequence[float] | np.ndarray,
    tasks_s1: Sequence[str],
    scores_s2: Sequence[float] | np.ndarray,
    tasks_s2: Sequence[str],
    alpha: float = 0.05,
    episodes_s2: Sequence | np.ndarray | None = None,
) -> dict[str, float]:
    """Upper_T = mean(S1 scores of T) + conformal (1-alpha)-quantile of (S2 scores of T - that mean).

    With ``episodes_s2`` (an episode id per S2 window) the deviations are one per episode, the
    largest of its windows; without, one per window. Every task must have windows in both splits
    (a ``ValueError`` names the ones that do not).
    """
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1); got {alpha}")
    s1, s2 = np.asarray(scores_s1, dtype=np.float64), np.asarray(scores_s2, dtype=np.float64)
    t1, t2 = np.asarray(list(tasks_s1), dtype=object), np.asarray(list(tasks_s2), dtype=object)
    if s1.shape != t1.shape or s2.shape != t2.shape:
        raise ValueError(
            f"scores and tasks differ in length: S1 {s1.shape} vs {t1.shape}, S2 {s2.shape} vs {t2.shape}"
        )
    only1, only2 = sorted(set(t1) - set(t2)), sorted(set(t2) - set(t1))
    if only1 or only2:
        raise ValueError(f"each task needs windows in both splits; only in S1: {only1}, only in S2: {only2}")
    if episodes_s2 is not None:
        e2 = np.asarray(list(episodes_s2), dtype=object)
        if e2.shape != s2.shape:
            raise ValueError(
                f"episodes_s2 has shape {e2.shape}; expected one episode id per S2 score {s2.shape}"
            )
    out = {}
    for task in sorted(set(t1)):
        mu = float(s1[t1 == task].mean())
        deviations = s2[t2 == task] - mu
        if episodes_s2 is not None:
            ids = e2[t2 == task]
            deviations = np.array([deviations[ids == e].max() for e in dict.fromkeys(ids)])
        out[str(task)] = mu + conformal_quantile(deviations, 1.0 - alpha)
    return out

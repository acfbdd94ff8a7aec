"""Training-data debiasing (paper supp. C): per-window weights from stage-1 scores.

Early-motion windows of a task are near-duplicates (every demonstration starts alike) and dominate
the data; the windows around grasps vary more and are rare. After stage 1 the model scores every
training window; within each task the scores are binned (equal-width bins over the 1st-99th
percentile range) and every window gets weight ``1 / (windows in its bin)``, so each score level
gets about the same share of samples: crowded low-score (easy, redundant) bins are drawn less, the
sparse high-score (hard, rare) bins more. The ratio of largest to smallest weight is capped
(``max_ratio``) so that a few outliers cannot take over, and each task keeps its share of samples.

>>> # 8 crowded windows share half the mass, the 2 rare ones the other half
>>> w = balanced_hard_weights([0.0] * 8 + [5.0, 5.5], ["a"] * 10, n_bins=2)
>>> float(w[0]), float(w[-1])
(0.0625, 0.25)
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np
import torch
from torch.utils.data import Sampler


def balanced_hard_weights(
    scores: Sequence[float] | np.ndarray, tasks: Sequence[str], n_bins: int = 10, max_ratio: float = 10.0
) -> np.ndarray:
    """Sampling weights (sum 1) that flatten each task's stage-1 score histogram; see module docs."""
    s = np.asarray(scores, dtype=np.float64)
    t = np.asarray(list(tasks), dtype=object)
    if s.shape != t.shape or s.ndim != 1 or len(s) == 0:
        raise ValueError(f"scores and tasks must be non-empty and equally long; got {s.shape} and {t.shape}")
    if not np.isfinite(s).all():
        raise ValueError(f"stage-1 scores must be finite; got {s[~np.isfinite(s)][:3]} among them")
    if n_bins < 1 or max_ratio < 1:
        raise ValueError(f"n_bins must be >= 1 and max_ratio >= 1; got {n_bins}, {max_ratio}")
    w = np.zeros_like(s)
    for task in dict.fromkeys(t):
        m = t == task
        lo, hi = np.percentile(s[m], [1.0, 99.0])
        if hi <= lo:
            bins = np.zeros(m.sum(), dtype=np.int64)
        else:
            bins = np.clip(((s[m] - lo) / (hi - lo) * n_bins).astype(np.int64), 0, n_bins - 1)
        counts = np.bincount(bins, minlength=n_bins)
        wt = 1.0 / counts[bins]
        wt = np.minimum(wt, max_ratio * wt.min())
        w[m] = wt / wt.sum() * m.mean()  # the task keeps its share of the data
    return w / w.sum()


class BalancedHardSampler(Sampler[int]):
    """Draws ``num_samples`` window indices with replacement, with probabilities ``weights``.

    Deterministic per epoch: indices depend only on ``seed`` and the epoch set by :meth:`set_epoch`.
    """

    def __init__(self, weights: Sequence[float] | np.ndarray, num_samples: int | None = None, seed: int = 0):
        self.weights = torch.as_tensor(np.asarray(weights, dtype=np.float64))
        if self.weights.ndim != 1 or len(self.weights) == 0 or not bool((self.weights >= 0).all()):
            raise ValueError("weights must be a non-empty 1-D array of non-negative numbers")
        self.num_samples = len(self.weights) if num_samples is None else int(num_samples)
        self.seed = seed
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def indices(self) -> torch.Tensor:
        g = torch.Generator().manual_seed(self.seed * 100_003 + self.epoch)
        return torch.multinomial(self.weights, self.num_samples, replacement=True, generator=g)

    def __iter__(self) -> Iterator[int]:
        return iter(self.indices().tolist())

    def __len__(self) -> int:
        return self.num_samples

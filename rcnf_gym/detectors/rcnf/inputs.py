"""From a window batch (the contract in :mod:`rcnf_gym.data.windows`) to the flow's tensors.

Shared by scoring and training so that both see exactly the same inputs: points as given, the robot
state standardised with the training data's mean/std, the task as its sphere embedding.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from rcnf_gym.data.windows import ROBOT_STATE_DIM, WindowDataset, check_batch, iter_batches
from rcnf_gym.detectors.rcnf.config import RCNFConfig
from rcnf_gym.detectors.rcnf.embedding import TaskVocabulary


@dataclass
class StateNorm:
    """Per-feature mean and std of the robot state (16 numbers each)."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def identity(cls, dim: int = ROBOT_STATE_DIM) -> StateNorm:
        return cls(np.zeros(dim), np.ones(dim))

    @classmethod
    def fit(cls, dataset: WindowDataset, batch_size: int = 1024, min_std: float = 1e-6) -> StateNorm:
        """Mean/std over every frame of every window; constant features get std 1 (no blow-up)."""
        total, sq, n = 0.0, 0.0, 0
        for batch in iter_batches(dataset, batch_size):
            rs = np.asarray(batch["robot_state"], dtype=np.float64).reshape(-1, ROBOT_STATE_DIM)
            total, sq, n = total + rs.sum(0), sq + np.square(rs).sum(0), n + len(rs)
        if n == 0:
            raise ValueError("cannot fit robot-state statistics on an empty dataset")
        mean = total / n
        std = np.sqrt(np.maximum(sq / n - np.square(mean), 0.0))
        return cls(mean, np.where(std < min_std, 1.0, std))

    def to_dict(self) -> dict[str, list[float]]:
        return {"robot_state_mean": self.mean.tolist(), "robot_state_std": self.std.tolist()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> StateNorm:
        return cls(
            np.asarray(d["robot_state_mean"], np.float64), np.asarray(d["robot_state_std"], np.float64)
        )


def _tensor(x: Any, device: torch.device | str, dtype: torch.dtype) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.to(device=device, dtype=dtype)
    return torch.as_tensor(np.asarray(x), dtype=dtype, device=device)


def prepare(
    batch: Mapping[str, Any],
    cfg: RCNFConfig,
    vocab: TaskVocabulary,
    norm: StateNorm,
    device: torch.device | str = "cpu",
    dtype: torch.dtype = torch.float32,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Check ``batch`` and return ``(points, normalised robot state, task embeddings)`` tensors.

    Raises ``ValueError`` for shapes other than ``(B, T, N, 2)`` / ``(B, T, 16)`` with the model's T and
    N, or for NaN/inf values, and ``KeyError`` for tasks the vocabulary does not know.
    """
    check_batch(batch, window=cfg.window, num_points=cfg.num_points)
    x = _tensor(batch["points"], device, dtype)
    s = _tensor(batch["robot_state"], device, dtype)
    s = (s - _tensor(norm.mean, device, dtype)) / _tensor(norm.std, device, dtype)
    tau = _tensor(vocab.embed(list(batch["task"])), device, dtype)
    return x, s, tau

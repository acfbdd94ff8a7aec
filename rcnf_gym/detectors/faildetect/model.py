"""The logpZO model: a rectified-flow velocity field over the entangled observation window.

Training (FailDetect's ``logpZO/train.py``): ``x0`` = the observation ``O``, ``x1 ~ N(0, I)``,
``x_t = x0 + t (x1 - x0)`` with ``t ~ U[0, 1]``, and the U-Net regresses the straight-line velocity
``x1 - x0`` at the integer step ``int(t * time_scale)``. Score: one Euler step from ``t = 0`` lands at
``O + v(O, 0)``, the predicted noise; its squared norm ``||O + v(O, 0)||^2`` is high where ``O`` is
unlike the training observations.

The input is built by :func:`entangle`: per frame, the flattened point set and the robot state side by
side, standardised per channel, zero-padded along time to the U-Net's length multiple. The padded
frames are left out of the loss and of the score.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from rcnf_gym.data.windows import WindowDataset, check_batch, iter_batches
from rcnf_gym.detectors.faildetect.config import FailDetectConfig
from rcnf_gym.detectors.faildetect.unet import ConditionalUnet1D


@dataclass
class ObsNorm:
    """Per-channel mean and std of the entangled frame features (``2N + 16`` numbers each)."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, dataset: WindowDataset, batch_size: int = 1024, min_std: float = 1e-6) -> ObsNorm:
        """Mean/std over every frame of every window; constant channels get std 1 (no blow-up)."""
        total, sq, n = 0.0, 0.0, 0
        for batch in iter_batches(dataset, batch_size):
            f = _frames(batch)
            total, sq, n = total + f.sum(0), sq + np.square(f).sum(0), n + len(f)
        if n == 0:
            raise ValueError("cannot fit observation statistics on an empty dataset")
        mean = total / n
        std = np.sqrt(np.maximum(sq / n - np.square(mean), 0.0))
        return cls(mean, np.where(std < min_std, 1.0, std))

    def to_dict(self) -> dict[str, list[float]]:
        return {"obs_mean": self.mean.tolist(), "obs_std": self.std.tolist()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ObsNorm:
        return cls(np.asarray(d["obs_mean"], np.float64), np.asarray(d["obs_std"], np.float64))


def raw_frames(batch: Mapping[str, Any]) -> np.ndarray:
    """``(B, T, 2N + 16)``: each frame's points flattened, then its robot state (float64, unscaled)."""
    pts = _numpy(batch["points"])
    rs = _numpy(batch["robot_state"])
    return np.concatenate([pts.reshape(*pts.shape[:2], -1), rs], axis=-1)


def _frames(batch: Mapping[str, Any]) -> np.ndarray:
    f = raw_frames(batch)
    return f.reshape(-1, f.shape[-1])


def _numpy(x: Any) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def entangle(
    batch: Mapping[str, Any], cfg: FailDetectConfig, norm: ObsNorm, device: torch.device | str = "cpu"
) -> torch.Tensor:
    """Checked, standardised, zero-padded input ``(B, padded_window, 2N + 16)`` (float32)."""
    check_batch(batch, window=cfg.window, num_points=cfg.num_points)
    x = (raw_frames(batch) - norm.mean) / norm.std
    pad = cfg.padded_window - cfg.window
    if pad:
        x = np.concatenate([x, np.zeros((x.shape[0], pad, x.shape[2]))], axis=1)
    return torch.as_tensor(x, dtype=torch.float32, device=device)


class LogpZO(nn.Module):
    """U-Net velocity field plus (optionally) a learned embedding per task as its global condition."""

    def __init__(self, cfg: FailDetectConfig, num_tasks: int) -> None:
        super().__init__()
        self.cfg = cfg
        self.task_embedding = nn.Embedding(num_tasks, cfg.task_dim) if cfg.task_dim else None
        self.unet = ConditionalUnet1D(
            cfg.input_dim,
            global_cond_dim=cfg.task_dim,
            step_embed_dim=cfg.step_embed_dim,
            down_dims=cfg.down_dims,
            kernel_size=cfg.kernel_size,
            n_groups=cfg.n_groups,
        )

    def velocity(self, x: torch.Tensor, step: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        cond = self.task_embedding(task) if self.task_embedding is not None else None
        return self.unet(x, step, cond)

    def loss(
        self, x0: torch.Tensor, task: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Rectified flow matching loss per window, ``(B,)``, over the real (unpadded) frames."""
        x1 = torch.randn(x0.shape, generator=generator, device=x0.device)
        t = torch.rand(len(x0), generator=generator, device=x0.device)
        xt = x0 + t[:, None, None] * (x1 - x0)
        v = self.velocity(xt, (t * self.cfg.time_scale).long(), task)
        return (v - (x1 - x0))[:, : self.cfg.window].pow(2).mean(dim=(1, 2))

    def forward(self, x: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        """The logpZO score ``||O + v(O, 0)||^2`` per window, ``(B,)``."""
        z = x + self.velocity(x, torch.zeros_like(task), task)  # step 0 (zeros_like: traces batch-free)
        return z[:, : self.cfg.window].pow(2).sum(dim=(1, 2))

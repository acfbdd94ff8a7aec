"""Training glue for FailDetect's logpZO: rectified flow matching on normal windows.

As in the official ``logpZO/train.py``: Adam at a constant learning rate of 1e-4, batches of 128,
a fresh noise sample and flow time per window and step. The training windows are turned into one
input tensor up front (``M x T x (2N+16)`` float32: about 0.3 GB for 40k windows of 64 points), so an
epoch does no window assembly. All randomness comes from ``seed``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from tqdm.auto import tqdm

from rcnf_gym.data.windows import WindowDataset, iter_batches

if TYPE_CHECKING:
    from rcnf_gym.detectors.faildetect.detector import FailDetectDetector


@dataclass
class FailDetectTrainConfig:
    """Optimisation settings (batch size and learning rate are the official code's)."""

    epochs: int = 100
    batch_size: int = 128
    lr: float = 1e-4
    seed: int = 0
    device: str = "cpu"
    progress: bool = True
    val_windows: int = 4096
    """validation loss on at most this many windows (a fixed subsample, fixed noise)."""

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or self.lr <= 0:
            raise ValueError(
                f"need epochs >= 1, batch_size >= 1, lr > 0; got {self.epochs}, {self.batch_size}, {self.lr}"
            )
        if self.device.startswith("cuda") and not torch.cuda.is_available():
            raise RuntimeError(f"device={self.device!r} was asked for but torch sees no CUDA device")


def dataset_inputs(
    det: FailDetectDetector, dataset: WindowDataset, batch_size: int = 1024
) -> tuple[torch.Tensor, torch.Tensor]:
    """All windows of ``dataset`` as model inputs ``(M, T', 2N+16)`` and task indices ``(M,)``."""
    xs, ks = [], []
    for batch in iter_batches(dataset, batch_size):
        x, k = det.inputs(batch)
        xs.append(x)
        ks.append(k)
    return torch.cat(xs), torch.cat(ks)


@torch.no_grad()
def flow_loss(det: FailDetectDetector, x: torch.Tensor, k: torch.Tensor, seed: int = 12345) -> float:
    """Mean flow-matching loss of ``det`` on inputs ``x`` with fixed noise (comparable across epochs)."""
    model = det.model
    assert model is not None
    model.eval()
    g = torch.Generator(device=x.device).manual_seed(seed)
    total = sum(float(model.loss(x[i : i + 1024], k[i : i + 1024], g).sum()) for i in range(0, len(x), 1024))
    return total / max(len(x), 1)


def fit_faildetect(
    det: FailDetectDetector,
    train: WindowDataset,
    val: WindowDataset | None = None,
    out_dir: str | Path | None = None,
    **kw: Any,
) -> list[dict[str, Any]]:
    """Train ``det`` from scratch on ``train``; ``kw`` are :class:`FailDetectTrainConfig` fields."""
    from rcnf_gym.detectors.faildetect.model import ObsNorm
    from rcnf_gym.detectors.rcnf.embedding import TaskVocabulary

    cfg = FailDetectTrainConfig(**kw)
    if len(train) == 0:
        raise ValueError("the training set has no windows")
    shape = tuple(np.shape(train[0]["points"]))
    if shape[:2] != (det.config.window, det.config.num_points):
        raise ValueError(
            f"training windows have points of shape {shape} but the model expects "
            f"(T={det.config.window}, N={det.config.num_points}, 2): set window/num_points to match the data"
        )
    vocab = TaskVocabulary.build(train.tasks, getattr(train, "prompts", None), dim=2)
    det.device = torch.device(cfg.device)
    det.build(vocab, ObsNorm.fit(train), seed=cfg.seed)
    model = det.model
    assert model is not None
    x_train, k_train = dataset_inputs(det, train)
    x_val = k_val = None
    if val is not None and len(val):
        x_val, k_val = dataset_inputs(det, val)
        pick = torch.randperm(len(x_val), generator=torch.Generator().manual_seed(0))[: cfg.val_windows]
        x_val, k_val = x_val[pick], k_val[pick]
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    g = torch.Generator(device=det.device).manual_seed(cfg.seed)
    det.history = []
    n = len(x_train)
    for epoch in range(cfg.epochs):
        t0 = time.perf_counter()
        model.train()
        order = torch.randperm(n, generator=torch.Generator().manual_seed(cfg.seed * 100_003 + epoch))
        total = 0.0
        bar = tqdm(
            range(0, n, cfg.batch_size), desc=f"epoch {epoch + 1}/{cfg.epochs}", disable=not cfg.progress
        )
        for start in bar:
            idx = order[start : start + cfg.batch_size].to(det.device)
            loss = model.loss(x_train[idx], k_train[idx], g).mean()
            if not torch.isfinite(loss):
                raise FloatingPointError(
                    f"training loss became {loss.item()} at epoch {epoch}, batch {start}"
                )
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        entry = {
            "epoch": epoch,
            "train_loss": total / n,
            "val_loss": flow_loss(det, x_val, k_val) if x_val is not None else None,
            "seconds": time.perf_counter() - t0,
        }
        det.history.append(entry)
        if cfg.progress:
            tqdm.write(f"epoch {epoch + 1}: train {entry['train_loss']:.4f}, val {entry['val_loss']}")
    model.eval()
    if out_dir is not None:
        out = Path(out_dir)
        det.save(out / "model.pt")
        (out / "history.json").write_text(json.dumps(det.history, indent=1))
    return det.history

"""Training glue for RC-NF: maximum likelihood with the paper's two-stage schedule (supp. Alg. 1).

Stage 1 draws every training window once per epoch in a random order; from ``stage2_epoch`` on, the
model of that moment scores all training windows once and a
:class:`~rcnf_gym.detectors.rcnf.sampler.BalancedHardSampler` draws the windows for the remaining
epochs. Every epoch ends with a validation pass and an atomic ``last.pt`` (detector checkpoint plus
optimizer state, stage-2 weights and history) in ``out_dir``; ``resume=True`` continues from it, and
gives the same weights as an uninterrupted run: all randomness comes from ``seed`` and the epoch number.
At the end ``model.pt`` (the detector), ``history.json`` and ``loss.png`` are written.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from tqdm.auto import tqdm

from rcnf_gym.data.windows import WindowDataset, iter_batches, to_batch
from rcnf_gym.detectors.base import read_checkpoint
from rcnf_gym.detectors.rcnf.config import RCNFConfig, refuse_other_config
from rcnf_gym.detectors.rcnf.embedding import TaskVocabulary
from rcnf_gym.detectors.rcnf.inputs import StateNorm
from rcnf_gym.detectors.rcnf.sampler import BalancedHardSampler, balanced_hard_weights

if TYPE_CHECKING:
    from rcnf_gym.detectors.rcnf.detector import RCNFDetector


@dataclass
class TrainConfig:
    """Optimisation settings (the paper fixes 100 epochs and the two stages; the rest is ours)."""

    epochs: int = 100
    batch_size: int = 256
    lr: float = 1e-3
    """peak learning rate of Adam, cosine-annealed to 0 over ``epochs``."""
    weight_decay: float = 0.0
    stage2_epoch: int | None = None
    """first epoch drawn by BalancedHardSampler; default ``epochs // 2``; ``>= epochs`` turns stage 2 off."""
    n_bins: int = 10
    max_ratio: float = 10.0
    grad_clip: float = 10.0
    seed: int = 0
    device: str = "cpu"
    progress: bool = True
    eval_batch_size: int = 1024

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or self.lr <= 0:
            raise ValueError(
                f"need epochs >= 1, batch_size >= 1, lr > 0; got {self.epochs}, {self.batch_size}, {self.lr}"
            )
        if self.device.startswith("cuda") and not torch.cuda.is_available():
            raise RuntimeError(f"device={self.device!r} was asked for but torch sees no CUDA device")

    @property
    def stage2(self) -> int:
        return self.epochs // 2 if self.stage2_epoch is None else self.stage2_epoch


@torch.no_grad()
def dataset_nll(
    det: RCNFDetector, dataset: WindowDataset, batch_size: int = 1024
) -> tuple[np.ndarray, list[str]]:
    """Per-window scores with the eager model (no tracing), and the windows' task keys."""
    model = det.model
    assert model is not None
    model.eval()
    scores, tasks = [], []
    for batch in iter_batches(dataset, batch_size):
        scores.append(model.nll(*det.inputs(batch)).double().cpu().numpy())
        tasks += list(batch["task"])
    return np.concatenate(scores), tasks


def _start(det: RCNFDetector, train: WindowDataset, last: Path | None, seed: int) -> dict[str, Any]:
    """Resume from ``last`` if given (returns its training state), else build a fresh flow."""
    if last is not None:
        ckpt = read_checkpoint(last, kind=det.kind)
        if "training" not in ckpt:
            raise ValueError(f"{str(last)!r} has no training state to resume from")
        saved = RCNFConfig.from_dict(dict(ckpt["config"]))
        refuse_other_config(det.config, saved, str(last))
        det.config = saved
        det.restore(ckpt)
        unknown = sorted(set(train.tasks) - set(det.tasks))
        if unknown:
            raise ValueError(f"cannot resume: training data has tasks {unknown} unknown to {str(last)!r}")
        return dict(ckpt["training"])
    vocab = TaskVocabulary.build(
        train.tasks, getattr(train, "prompts", None), det.config.window, det.config.radius
    )
    det.build(vocab, StateNorm.fit(train), seed=seed)
    det.history = []
    return {}


def fit_rcnf(
    det: RCNFDetector,
    train: WindowDataset,
    val: WindowDataset | None = None,
    out_dir: str | Path | None = None,
    resume: bool = False,
    **kw: Any,
) -> list[dict[str, Any]]:
    """Train ``det`` on ``train``; ``kw`` are :class:`TrainConfig` fields. Returns the per-epoch history."""
    cfg = TrainConfig(**kw)
    if len(train) == 0:
        raise ValueError("the training set has no windows")
    if val is not None and len(val) == 0:
        val = None
    shape = tuple(np.shape(train[0]["points"]))
    if shape[:2] != (det.config.window, det.config.num_points):
        raise ValueError(
            f"training windows have points of shape {shape} but the model expects "
            f"(T={det.config.window}, N={det.config.num_points}, 2): set window/num_points to match the data"
        )
    out = Path(out_dir) if out_dir is not None else None
    last = out / "last.pt" if out is not None else None
    if resume and out is None:
        raise ValueError("resume=True needs out_dir (where last.pt lives)")
    det.device = torch.device(cfg.device)
    state = _start(det, train, last if resume and last is not None and last.is_file() else None, cfg.seed)
    model = det.model
    assert model is not None
    model.to(det.device)
    # fused: one kernel for all ~700 parameter tensors (4x faster a step than the loop over them)
    fused = all(p.device.type in ("cpu", "cuda") and p.is_floating_point() for p in model.parameters())
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, fused=fused)
    if "optimizer" in state:
        opt.load_state_dict(state["optimizer"])
    weights = state.get("weights")
    best = min((h["val_loss"] for h in det.history if h.get("val_loss") is not None), default=math.inf)
    n = len(train)
    for epoch in range(int(state.get("epoch", -1)) + 1, cfg.epochs):
        t0 = time.perf_counter()
        if epoch >= cfg.stage2 and weights is None:
            scores, tasks = dataset_nll(det, train, cfg.eval_batch_size)
            weights = torch.as_tensor(balanced_hard_weights(scores, tasks, cfg.n_bins, cfg.max_ratio))
        if weights is None:
            order = torch.randperm(n, generator=torch.Generator().manual_seed(cfg.seed * 100_003 + epoch))
        else:
            sampler = BalancedHardSampler(weights.numpy(), n, seed=cfg.seed)
            sampler.set_epoch(epoch)
            order = sampler.indices()
        for group in opt.param_groups:
            group["lr"] = cfg.lr * 0.5 * (1 + math.cos(math.pi * epoch / cfg.epochs))
        model.train()
        total, count = 0.0, 0
        bar = tqdm(
            range(0, n, cfg.batch_size), desc=f"epoch {epoch + 1}/{cfg.epochs}", disable=not cfg.progress
        )
        for start in bar:
            idx = order[start : start + cfg.batch_size].numpy()
            loss = model.nll(*det.inputs(to_batch(train, idx))).mean()
            if not torch.isfinite(loss):
                raise FloatingPointError(
                    f"training loss became {loss.item()} at epoch {epoch}, batch {start}"
                )
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            total, count = total + loss.item() * len(idx), count + len(idx)
            bar.set_postfix(loss=f"{total / count:.4f}")
        val_loss = float(dataset_nll(det, val, cfg.eval_batch_size)[0].mean()) if val is not None else None
        det.history.append(
            {
                "epoch": epoch,
                "stage": 1 if weights is None else 2,
                "lr": opt.param_groups[0]["lr"],
                "train_loss": total / count,
                "val_loss": val_loss,
                "seconds": time.perf_counter() - t0,
            }
        )
        det.invalidate()
        if cfg.progress:
            tqdm.write(
                f"epoch {epoch + 1}: train {total / count:.4f}" + (f", val {val_loss:.4f}" if val else "")
            )
        if out is not None:
            training = {
                "epoch": epoch,
                "optimizer": opt.state_dict(),
                "weights": weights,
                "config": asdict(cfg),
            }
            det.save(out / "last.pt", extra={"training": training})
            if val_loss is not None and val_loss < best:
                best = val_loss
                det.save(out / "best.pt")
    model.eval()
    det.invalidate()
    if out is not None:
        det.save(out / "model.pt")
        (out / "history.json").write_text(json.dumps(det.history, indent=1))
        plot_history(det.history, out / "loss.png")
    return det.history


def plot_history(history: list[dict[str, Any]], path: str | Path) -> Path:
    """Train/validation loss per epoch (stage 2 shaded) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [h["epoch"] + 1 for h in history]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(ep, [h["train_loss"] for h in history], label="train")
    if any(h.get("val_loss") is not None for h in history):
        ax.plot(ep, [h.get("val_loss") for h in history], label="validation")
    stage2 = [e for e, h in zip(ep, history, strict=True) if h["stage"] == 2]
    if stage2:
        ax.axvspan(stage2[0] - 0.5, stage2[-1] + 0.5, color="0.9", label="stage 2 (BalancedHardSampler)")
    ax.set_xlabel("epoch")
    ax.set_ylabel("NLL (nats per number)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)

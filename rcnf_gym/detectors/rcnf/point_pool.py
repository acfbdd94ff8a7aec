"""RCPQNet's per-point layer, ``mean_n relu(W x_n + b + f)``, with a backward that fits in cache.

Every flow step runs this twice (one per branch) on ``(frames, N points, 2)`` inputs with a hidden
width ``H``. Written as ``F.linear -> relu -> mean``, autograd keeps the ``(frames, N, H)``
activation of every call for the backward pass and runs matmuls with an inner size of 2, which CPU
BLAS does badly: on one CPU core that was most of an RC-NF training step. :func:`pooled_relu_linear`
computes the same function without the ``(frames, N, H)`` tensor, keeps only the inputs, and
recomputes the activation in the backward pass: with the fused C++ kernel of
:mod:`~rcnf_gym.detectors.rcnf.pool_kernel` (one pass over the points, built on first use), or,
where that cannot be built or does not take the inputs, in chunks of frames small enough to stay in
cache (``benchmarks/train_speed.py`` measures the three). Without gradients it keeps nothing, which
makes scoring a large batch about twice as fast (``benchmarks/score_speed.py``). On a GPU and while
tracing it is the plain expression.

>>> import torch
>>> x, w, b = torch.randn(3, 5, 2), torch.randn(4, 2), torch.randn(4)
>>> torch.allclose(pooled_relu_linear(x, w, b), torch.relu(x @ w.T + b).mean(1))
True
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager
from typing import Any

import torch
import torch.nn.functional as F
from torch.autograd.function import once_differentiable

from rcnf_gym.detectors.rcnf.pool_kernel import kernel_fits, load_kernel

CHUNK_ELEMENTS = 1 << 17
"""Activation elements (frames x points x H) per chunk: 512 KB of float32, a core's L2 cache here."""

MODES = ("kernel", "chunks", "plain")
_mode = "kernel"


@contextmanager
def pooling(mode: str) -> Iterator[None]:
    """Within it, :func:`pooled_relu_linear` runs one way (to compare them): ``"kernel"`` (the
    default; the chunks where the kernel is not available), ``"chunks"`` or ``"plain"`` autograd.

    >>> with pooling("chunks"):
    ...     pass
    """
    global _mode
    if mode not in MODES:
        raise ValueError(f"unknown pooling mode {mode!r}; expected one of {MODES}")
    before, _mode = _mode, mode
    try:
        yield
    finally:
        _mode = before


def plain_autograd() -> AbstractContextManager[None]:
    """``pooling("plain")``: the plain expression, with or without gradients.

    >>> with plain_autograd():
    ...     pass
    """
    return pooling("plain")


def _plain(
    x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, frame: torch.Tensor | None
) -> torch.Tensor:
    pre = F.linear(x, weight, bias)
    return F.relu(pre if frame is None else pre + frame.unsqueeze(-2)).mean(dim=-2)


def _preactivation(
    x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, frame: torch.Tensor | None
) -> torch.Tensor:
    """``x W^T + b + f`` of one chunk, ``(c, N, H)``: one product, then one in-place add."""
    c, n, _ = x.shape
    pre = torch.mm(x.reshape(c * n, -1), weight.t()).view(c, n, -1)
    return pre.add_(bias if frame is None else (frame + bias).unsqueeze(1))


def _activation(
    x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, frame: torch.Tensor | None
) -> torch.Tensor:
    """``relu(x W^T + b + f)`` of one chunk, ``(c, N, H)``, computed in place."""
    return _preactivation(x, weight, bias, frame).clamp_(min=0)


def _chunk_frames(x: torch.Tensor, weight: torch.Tensor) -> int:
    """Frames per chunk of ``x (frames, N, D)``: ``CHUNK_ELEMENTS`` activation elements, at least one frame."""
    return max(1, CHUNK_ELEMENTS // (x.shape[1] * weight.shape[0]))


def _pooled_chunks(
    x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, frame: torch.Tensor | None, chunk: int
) -> torch.Tensor:
    """The pooled activation ``(frames, H)``, ``chunk`` frames at a time (keeps no activation)."""
    out = x.new_empty(x.shape[0], weight.shape[0])
    for i in range(0, x.shape[0], chunk):
        f = None if frame is None else frame[i : i + chunk]
        out[i : i + chunk] = _activation(x[i : i + chunk], weight, bias, f).mean(dim=1)
    return out


class _KernelPooledReluLinear(torch.autograd.Function):
    @staticmethod
    def forward(
        ctx: Any, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, frame: Any
    ) -> torch.Tensor:
        ctx.save_for_backward(x, weight, bias, frame)
        return load_kernel().forward(x, weight, bias, _or_empty(frame, x))

    @staticmethod
    @once_differentiable  # the backward recomputes outside autograd: no gradient of a gradient
    def backward(ctx: Any, grad_out: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        x, weight, bias, frame = ctx.saved_tensors
        grad_x, grad_w, grad_b, grad_f = load_kernel().backward(
            grad_out, x, weight, bias, _or_empty(frame, x), ctx.needs_input_grad[0]
        )
        return (
            grad_x if ctx.needs_input_grad[0] else None,
            grad_w,
            grad_b,
            grad_f if frame is not None else None,
        )


def _or_empty(frame: torch.Tensor | None, x: torch.Tensor) -> torch.Tensor:
    return x.new_empty(0) if frame is None else frame


class _PooledReluLinear(torch.autograd.Function):
    @staticmethod
    def forward(
        ctx: Any, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, frame: Any
    ) -> torch.Tensor:
        ctx.chunk = _chunk_frames(x, weight)
        ctx.save_for_backward(x, weight, bias, frame)
        return _pooled_chunks(x, weight, bias, frame, ctx.chunk)

    @staticmethod
    @once_differentiable  # the backward recomputes outside autograd: no gradient of a gradient
    def backward(ctx: Any, grad_out: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        x, weight, bias, frame = ctx.saved_tensors
        n, hidden = x.shape[1], weight.shape[0]
        need_x = ctx.needs_input_grad[0]
        grad_x = torch.empty_like(x) if need_x else None
        grad_wt = x.new_zeros(x.shape[2], hidden)  # W's gradient, transposed: the fast matmul layout
        grad_frame = x.new_empty(x.shape[0], hidden)
        grad_out = grad_out / n
        for i in range(0, x.shape[0], ctx.chunk):
            xc = x[i : i + ctx.chunk]
            f = None if frame is None else frame[i : i + ctx.chunk]
            pre = _preactivation(xc, weight, bias, f)
            # d loss / d pre: the pooled gradient where pre > 0 (relu's backward, one fused pass)
            grad_pre = torch.ops.aten.threshold_backward(
                grad_out[i : i + ctx.chunk].unsqueeze(1).expand_as(pre), pre, 0
            )
            grad_frame[i : i + ctx.chunk] = grad_pre.sum(dim=1)
            flat = grad_pre.view(-1, hidden)
            grad_wt.addmm_(xc.reshape(-1, x.shape[2]).t(), flat)
            if grad_x is not None:
                # g W column by column: matrix-vector products, ~3x faster than a matmul with outer size 2
                gx = grad_x[i : i + ctx.chunk].view(-1, x.shape[2])
                for d in range(x.shape[2]):
                    torch.mv(flat, weight[:, d], out=gx[:, d])
        return grad_x, grad_wt.t(), grad_frame.sum(dim=0), grad_frame if frame is not None else None


def pooled_relu_linear(
    x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, frame: torch.Tensor | None = None
) -> torch.Tensor:
    """``relu(x W^T + b + f).mean(over points)``: ``x (..., N, D)``, ``frame (..., H)`` -> ``(..., H)``.

    ``frame`` is a per-frame term added to every point's pre-activation (the positional branch's
    centroid and radius); ``None`` adds nothing.
    """
    if _mode == "plain" or x.device.type != "cpu" or torch.jit.is_tracing():
        return _plain(x, weight, bias, frame)
    grad = torch.is_grad_enabled() and any(
        t is not None and t.requires_grad for t in (x, weight, bias, frame)
    )
    lead = x.shape[:-2]
    flat_x = x.reshape(-1, *x.shape[-2:]).contiguous()
    flat_f = None if frame is None else frame.reshape(-1, frame.shape[-1]).contiguous()
    weight, bias = weight.contiguous(), bias.contiguous()
    if _mode == "kernel" and kernel_fits(flat_x, weight, bias, flat_f):
        if grad:
            out = _KernelPooledReluLinear.apply(flat_x, weight, bias, flat_f)
        else:
            out = load_kernel().forward(flat_x, weight, bias, _or_empty(flat_f, flat_x))
    elif grad:
        out = _PooledReluLinear.apply(flat_x, weight, bias, flat_f)
    else:
        out = _pooled_chunks(flat_x, weight, bias, flat_f, _chunk_frames(flat_x, weight))
    return out.view(*lead, weight.shape[0])

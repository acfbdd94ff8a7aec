"""Two operations of the inference forms that ONNX Runtime runs as one fused node each.

:func:`attention` (multi-head scaled dot-product attention) and :func:`skip_layer_norm` (a residual
sum and its LayerNorm) run as PyTorch code, except while a graph is exported for ONNX Runtime
(inside :func:`onnxruntime_ops`): there they export as ONNX Runtime's own ``MultiHeadAttention``
and ``SkipLayerNormalization`` (domain ``com.microsoft``), each in place of about ten standard
nodes. At batch 1 a node's dispatch costs more than its arithmetic, so this is what makes the
exported RC-NF fast (``benchmarks/detector_speed.py``). Outside it, an export holds standard
ONNX operators only (``rcnf-gym export --portable``: TensorRT and other runtimes).

>>> import torch
>>> q, k, v = torch.randn(1, 3, 8), torch.randn(1, 5, 8), torch.randn(1, 5, 8)
>>> attention(q, k, v, heads=2).shape
torch.Size([1, 3, 8])
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

CONTRIB_DOMAIN = "com.microsoft"
_contrib = False


@contextmanager
def onnxruntime_ops() -> Iterator[None]:
    """Within it, an ONNX export writes the fused ONNX Runtime nodes (see the module docs).

    >>> with onnxruntime_ops():
    ...     pass
    """
    global _contrib
    before, _contrib = _contrib, True
    try:
        yield
    finally:
        _contrib = before


def _exporting_contrib() -> bool:
    return _contrib and torch.onnx.is_in_onnx_export()


class _MultiHeadAttention(torch.autograd.Function):
    @staticmethod
    def forward(ctx: Any, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, heads: int) -> torch.Tensor:
        return _attention(q, k, v, heads)

    @staticmethod
    def symbolic(g: Any, q: Any, k: Any, v: Any, heads: int) -> Any:
        out = g.op(f"{CONTRIB_DOMAIN}::MultiHeadAttention", q, k, v, num_heads_i=heads)
        out.setType(q.type())
        return out


class _SkipLayerNorm(torch.autograd.Function):
    @staticmethod
    def forward(
        ctx: Any,
        x: torch.Tensor,
        skip: torch.Tensor,
        weight: torch.Tensor,
        bias: torch.Tensor,
        add_bias: torch.Tensor,
        eps: float,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        total = x + skip + add_bias
        return F.layer_norm(total, weight.shape, weight, bias, eps), total

    @staticmethod
    def symbolic(g: Any, x: Any, skip: Any, weight: Any, bias: Any, add_bias: Any, eps: float) -> Any:
        normed, _, _, total = g.op(
            f"{CONTRIB_DOMAIN}::SkipLayerNormalization",
            x,
            skip,
            weight,
            bias,
            add_bias,
            epsilon_f=eps,
            outputs=4,
        )
        normed.setType(x.type())
        total.setType(x.type())
        return normed, total


def _attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, heads: int) -> torch.Tensor:
    split = lambda t: t.unflatten(-1, (heads, -1)).transpose(1, 2)  # noqa: E731
    return F.scaled_dot_product_attention(split(q), split(k), split(v)).transpose(1, 2).flatten(2)


def attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, heads: int) -> torch.Tensor:
    """``softmax(q k^T / sqrt(d)) v`` over ``heads`` heads: ``q (B, S, D)``, ``k, v (B, L, D)`` -> ``(B, S, D)``."""
    if _exporting_contrib():
        return _MultiHeadAttention.apply(q, k, v, heads)
    return _attention(q, k, v, heads)


def skip_layer_norm(
    x: torch.Tensor, skip: torch.Tensor, norm: nn.LayerNorm, add_bias: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(norm(x + skip + add_bias), x + skip + add_bias)``: a residual sum and its LayerNorm."""
    if _exporting_contrib():
        return _SkipLayerNorm.apply(x, skip, norm.weight, norm.bias, add_bias, float(norm.eps))
    total = x + skip + add_bias
    return F.layer_norm(total, norm.normalized_shape, norm.weight, norm.bias, norm.eps), total

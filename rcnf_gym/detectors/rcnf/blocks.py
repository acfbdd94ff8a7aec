"""Small building blocks of RCPQNet, written for low per-call overhead at batch 1 on a CPU.

- :class:`Attention`: multi-head (self- or cross-) attention on ``F.scaled_dot_product_attention``;
- :class:`Block`: pre-norm Transformer block (attention + MLP); ``Block(..., cross=True)`` attends to a memory;
- :class:`MultiStreamGRU`: S independent GRUs run as one ``nn.GRU`` with block-diagonal weights (the
  off-diagonal blocks start at zero and their gradients are masked, so they stay exactly zero), because
  one GRU call costs about as much as one of the S small ones.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def apply_linear(layer: nn.Linear, x: torch.Tensor) -> torch.Tensor:
    """``layer(x)`` without ``nn.Module.__call__``'s overhead."""
    return F.linear(x, layer.weight, layer.bias)  # skips nn.Module.__call__: ~2 us a call at batch 1


def _ln(layer: nn.LayerNorm, x: torch.Tensor) -> torch.Tensor:
    return F.layer_norm(x, layer.normalized_shape, layer.weight, layer.bias, layer.eps)


class MLP(nn.Module):
    """``Linear -> GELU (tanh approximation: 5x cheaper than erf on a CPU) -> Linear``."""

    def __init__(self, d_in: int, hidden: int, d_out: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(d_in, hidden)
        self.fc2 = nn.Linear(hidden, d_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return apply_linear(self.fc2, F.gelu(apply_linear(self.fc1, x), approximate="tanh"))


class Attention(nn.Module):
    """``softmax(q k^T / sqrt(d)) v`` over ``heads`` heads; ``q`` from ``x``, ``k, v`` from ``memory``."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(dim, 2 * dim)
        self.out = nn.Linear(dim, dim)

    def _split(self, t: torch.Tensor) -> torch.Tensor:
        return t.unflatten(-1, (self.heads, -1)).transpose(1, 2)

    def forward(self, x: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        k, v = apply_linear(self.kv, memory).chunk(2, dim=-1)
        h = F.scaled_dot_product_attention(
            self._split(apply_linear(self.q, x)), self._split(k), self._split(v)
        )
        return apply_linear(self.out, h.transpose(1, 2).flatten(2))


class Block(nn.Module):
    """Pre-norm Transformer block: ``x + Attn(LN(x), memory)`` then ``+ MLP(LN(.))``.

    Self-attention when called with one argument (an encoder layer), cross-attention with a memory.
    """

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.attn = Attention(dim, heads)
        self.norm2 = nn.LayerNorm(dim)
        self.mlp = MLP(dim, 2 * dim, dim)

    def forward(self, x: torch.Tensor, memory: torch.Tensor | None = None) -> torch.Tensor:
        h = _ln(self.norm1, x)
        x = x + self.attn(h, h if memory is None else memory)
        return x + self.mlp(_ln(self.norm2, x))


class MultiStreamGRU(nn.Module):
    """``streams`` independent GRUs of size ``hidden``: ``(B, L, S*H) -> (B, L, S*H)``, stream ``i`` in block ``i``."""

    def __init__(self, hidden: int, streams: int) -> None:
        super().__init__()
        self.gru = nn.GRU(hidden * streams, hidden * streams, batch_first=True)
        if streams > 1:
            block = torch.block_diag(*[torch.ones(hidden, hidden)] * streams)
            mask = block.repeat(3, 1)  # the r, z, n gate matrices are stacked along rows
            self.register_buffer("mask", mask)
            with torch.no_grad():
                for p in (self.gru.weight_ih_l0, self.gru.weight_hh_l0):
                    p.mul_(mask)
                    p.register_hook(self._mask_grad)

    def _mask_grad(self, grad: torch.Tensor) -> torch.Tensor:
        return grad * self.mask

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.gru(x)[0]

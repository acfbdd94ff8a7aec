"""A small conditional 1-D U-Net velocity field, laid out like diffusion policy's ``ConditionalUnet1D``.

FailDetect's logpZO model is diffusion policy's ``ConditionalUnet1D`` (no local condition,
``cond_predict_scale=False``: the condition adds a per-channel bias after each residual block's first
convolution). This is the same network with the same wiring, written out here so that rcnf-gym does
not depend on diffusion policy, and with smaller default widths (``down_dims``) so that it trains on a
CPU. The sequence axis is the window's time axis; channels are the per-frame observation features.
As in the original, every level but the last halves the length, so the length must be a multiple of
``2 ** (len(down_dims) - 1)``, and the skip connection of the first level is not used on the way up.

>>> import torch
>>> net = ConditionalUnet1D(input_dim=10, down_dims=(16, 32, 64), step_embed_dim=16, n_groups=4)
>>> net(torch.zeros(3, 12, 10), torch.zeros(3, dtype=torch.long)).shape
torch.Size([3, 12, 10])
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn


class SinusoidalPosEmb(nn.Module):
    """Transformer-style sine/cosine features of a (discrete) flow time step."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        if dim < 4 or dim % 2:
            raise ValueError(f"step embedding dim must be even and >= 4; got {dim}")
        half = dim // 2
        freqs = torch.exp(torch.arange(half) * -(math.log(10000.0) / (half - 1)))
        self.register_buffer("freqs", freqs, persistent=False)

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        arg = t.to(self.freqs.dtype)[:, None] * self.freqs[None]
        return torch.cat([arg.sin(), arg.cos()], dim=-1)


class Conv1dBlock(nn.Sequential):
    """Conv1d -> GroupNorm -> Mish."""

    def __init__(self, c_in: int, c_out: int, kernel_size: int, n_groups: int) -> None:
        super().__init__(
            nn.Conv1d(c_in, c_out, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(n_groups, c_out),
            nn.Mish(),
        )


class ConditionalResidualBlock1D(nn.Module):
    """Two conv blocks; the condition adds a channel bias after the first (FiLM bias only)."""

    def __init__(self, c_in: int, c_out: int, cond_dim: int, kernel_size: int, n_groups: int) -> None:
        super().__init__()
        self.block1 = Conv1dBlock(c_in, c_out, kernel_size, n_groups)
        self.block2 = Conv1dBlock(c_out, c_out, kernel_size, n_groups)
        self.cond_encoder = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, c_out))
        self.residual = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        out = self.block1(x) + self.cond_encoder(cond)[:, :, None]
        return self.block2(out) + self.residual(x)


class ConditionalUnet1D(nn.Module):
    """Velocity ``v(x, step, cond)`` for ``x`` of shape ``(B, L, input_dim)``; output has ``x``'s shape.

    ``step`` is the integer flow time (``round(t * time_scale)`` during training, 0 when scoring);
    ``global_cond`` (``(B, global_cond_dim)``, optional) is concatenated to the step embedding.
    """

    def __init__(
        self,
        input_dim: int,
        global_cond_dim: int = 0,
        step_embed_dim: int = 128,
        down_dims: Sequence[int] = (256, 512, 1024),
        kernel_size: int = 5,
        n_groups: int = 8,
    ) -> None:
        super().__init__()
        dims = [input_dim, *down_dims]
        if any(d % n_groups for d in down_dims):
            raise ValueError(
                f"every down_dims entry must be divisible by n_groups={n_groups}; got {down_dims}"
            )
        self.global_cond_dim = global_cond_dim
        self.step_encoder = nn.Sequential(
            SinusoidalPosEmb(step_embed_dim),
            nn.Linear(step_embed_dim, step_embed_dim * 4),
            nn.Mish(),
            nn.Linear(step_embed_dim * 4, step_embed_dim),
        )
        cond_dim = step_embed_dim + global_cond_dim
        in_out = list(zip(dims[:-1], dims[1:], strict=True))
        block = lambda a, b: ConditionalResidualBlock1D(a, b, cond_dim, kernel_size, n_groups)  # noqa: E731
        self.down = nn.ModuleList()
        for i, (a, b) in enumerate(in_out):
            last = i == len(in_out) - 1
            down = nn.Identity() if last else nn.Conv1d(b, b, 3, stride=2, padding=1)
            self.down.append(nn.ModuleList([block(a, b), block(b, b), down]))
        self.mid = nn.ModuleList([block(dims[-1], dims[-1]), block(dims[-1], dims[-1])])
        self.up = nn.ModuleList()
        for a, b in reversed(in_out[1:]):
            up = nn.ConvTranspose1d(a, a, 4, stride=2, padding=1)
            self.up.append(nn.ModuleList([block(b * 2, a), block(a, a), up]))
        self.final = nn.Sequential(
            Conv1dBlock(down_dims[0], down_dims[0], kernel_size, n_groups),
            nn.Conv1d(down_dims[0], input_dim, 1),
        )
        self.length_multiple = 2 ** (len(down_dims) - 1)

    def forward(
        self, x: torch.Tensor, step: torch.Tensor, global_cond: torch.Tensor | None = None
    ) -> torch.Tensor:
        if x.shape[1] % self.length_multiple:
            raise ValueError(f"sequence length {x.shape[1]} must be a multiple of {self.length_multiple}")
        cond = self.step_encoder(step)
        if global_cond is not None:
            cond = torch.cat([cond, global_cond], dim=-1)
        h = x.transpose(1, 2)
        skips = []
        for res1, res2, down in self.down:
            h = res2(res1(h, cond), cond)
            skips.append(h)
            h = down(h)
        for res in self.mid:
            h = res(h, cond)
        for res1, res2, up in self.up:
            h = res2(res1(torch.cat([h, skips.pop()], dim=1), cond), cond)
            h = up(h)
        return self.final(h).transpose(1, 2)

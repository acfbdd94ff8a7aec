"""Invertible layers of a Glow step over point windows ``x`` of shape ``(B, T, N, 2)``.

The time axis T plays Glow's channel role: ActNorm scales and shifts each time channel, the 1x1
convolution mixes time channels (the same T x T matrix at every point and coordinate). Each layer
returns ``(y, logdet)`` with ``logdet`` of shape ``(B,)`` and has an exact ``inverse``.
"""

from __future__ import annotations

import torch
from torch import nn


class ActNorm(nn.Module):
    """Per-channel affine ``y = (x + bias) * exp(log_scale)``, initialised from the first training batch.

    The first forward in training mode sets ``bias``/``log_scale`` so that this batch comes out with
    zero mean and unit variance per channel (Glow's data-dependent initialisation).
    """

    def __init__(self, channels: int, eps: float = 1e-6) -> None:
        super().__init__()
        self.bias = nn.Parameter(torch.zeros(channels))
        self.log_scale = nn.Parameter(torch.zeros(channels))
        self.register_buffer("initialized", torch.tensor(False))
        self.eps = eps

    @torch.no_grad()
    def initialize(self, x: torch.Tensor) -> None:
        """Set the parameters from ``x`` (channels on dim 1)."""
        dims = [0, *range(2, x.dim())]
        mean = x.mean(dim=dims)
        std = x.std(dim=dims, unbiased=False)
        self.bias.copy_(-mean)
        self.log_scale.copy_(-torch.log(std + self.eps))
        self.initialized.fill_(True)

    def _shape(self, x: torch.Tensor) -> list[int]:
        return [1, -1] + [1] * (x.dim() - 2)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.training and not bool(self.initialized):
            self.initialize(x)
        shape = self._shape(x)
        y = (x + self.bias.view(shape)) * torch.exp(self.log_scale.view(shape))
        per_channel = x[0, 0].numel()
        logdet = (self.log_scale.sum() * per_channel).expand(x.shape[0])
        return y, logdet

    def inverse(self, y: torch.Tensor) -> torch.Tensor:
        shape = self._shape(y)
        return y * torch.exp(-self.log_scale.view(shape)) - self.bias.view(shape)


class InvConv1x1(nn.Module):
    """Invertible 1x1 convolution over channels, LU-parametrised: ``W = P L (U + diag(sign * exp(log_s)))``.

    ``P`` (a permutation) and ``sign`` are fixed; ``L`` is unit lower-triangular, ``U`` strictly upper.
    Initialised from a random rotation, so ``log|det W| = sum(log_s)`` starts at 0.
    """

    def __init__(self, channels: int) -> None:
        super().__init__()
        w = torch.linalg.qr(torch.randn(channels, channels, dtype=torch.float64))[0]
        p, lower, upper = torch.linalg.lu(w)
        s = torch.diagonal(upper)
        self.register_buffer("perm", p.float())
        self.register_buffer("sign_s", torch.sign(s).float())
        self.register_buffer("lower_mask", torch.tril(torch.ones(channels, channels), -1))
        self.register_buffer("eye", torch.eye(channels))
        self.lower = nn.Parameter(lower.float())
        self.upper = nn.Parameter(torch.triu(upper, 1).float())
        self.log_s = nn.Parameter(torch.log(torch.abs(s)).float())

    def weight(self) -> torch.Tensor:
        lower = self.lower * self.lower_mask + self.eye
        upper = self.upper * self.lower_mask.T + torch.diag(self.sign_s * torch.exp(self.log_s))
        return self.perm @ lower @ upper

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        y = (self.weight() @ x.flatten(2)).view_as(x)
        per_channel = x[0, 0].numel()
        return y, (self.log_s.sum() * per_channel).expand(x.shape[0])

    def inverse(self, y: torch.Tensor) -> torch.Tensor:
        return (torch.linalg.inv(self.weight()) @ y.flatten(2)).view_as(y)

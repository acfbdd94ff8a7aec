"""The RC-NF flow: K Glow steps (ActNorm -> 1x1 conv over time -> RCPQNet coupling), prior N(mu_task, I).

``RCNF`` is the pure ``nn.Module``: it maps point windows ``x (B, T, N, 2)`` given the (normalised)
robot state ``s (B, T, 16)`` and task embedding ``tau (B, T)`` to ``z`` and gives exact log-densities.
Vocabulary, normalisation and scoring live in :mod:`.detector`; training in :mod:`.train`.

>>> import torch
>>> cfg = RCNFConfig(window=4, num_points=3, flow_steps=2, hidden=8, heads=2)
>>> flow = RCNF(cfg)
>>> x, s, tau = torch.randn(5, 4, 3, 2), torch.randn(5, 4, 16), torch.randn(5, 4)
>>> flow.nll(x, s, tau).shape
torch.Size([5])
"""

from __future__ import annotations

import math

import torch
from torch import nn

from rcnf_gym.detectors.rcnf.config import RCNFConfig
from rcnf_gym.detectors.rcnf.layers import ActNorm, InvConv1x1
from rcnf_gym.detectors.rcnf.rcpqnet import AffineCoupling


class FlowStep(nn.Module):
    """One Glow step; ``forward -> (y, logdet (B,))``, ``inverse`` undoes it."""

    def __init__(self, cfg: RCNFConfig) -> None:
        super().__init__()
        self.actnorm = ActNorm(cfg.window)
        self.conv = InvConv1x1(cfg.window)
        self.coupling = AffineCoupling(cfg)

    def forward(
        self, x: torch.Tensor, s: torch.Tensor, tau: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        x, ld1 = self.actnorm(x)
        x, ld2 = self.conv(x)
        x, ld3 = self.coupling(x, s, tau)
        return x, ld1 + ld2 + ld3

    def inverse(self, y: torch.Tensor, s: torch.Tensor, tau: torch.Tensor | None) -> torch.Tensor:
        return self.actnorm.inverse(self.conv.inverse(self.coupling.inverse(y, s, tau)))


class RCNF(nn.Module):
    """Robot-conditioned normalizing flow over point windows."""

    def __init__(self, cfg: RCNFConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.steps = nn.ModuleList(FlowStep(cfg) for _ in range(cfg.flow_steps))

    @property
    def event_dim(self) -> int:
        """Numbers per window: T * N * 2."""
        return self.cfg.window * self.cfg.num_points * 2

    def _tau(self, tau: torch.Tensor | None) -> torch.Tensor | None:
        return tau if self.cfg.task_embedding else None

    def forward(
        self, x: torch.Tensor, s: torch.Tensor, tau: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``z = f_c(x)`` and ``sum_k log|det df_k|``, shape ``(B,)``."""
        tau = self._tau(tau)
        logdet = x.new_zeros(x.shape[0])
        for step in self.steps:
            x, ld = step(x, s, tau)
            logdet = logdet + ld
        return x, logdet

    def inverse(self, z: torch.Tensor, s: torch.Tensor, tau: torch.Tensor | None = None) -> torch.Tensor:
        """``x = f_c^{-1}(z)``."""
        tau = self._tau(tau)
        for step in reversed(self.steps):
            z = step.inverse(z, s, tau)
        return z

    def prior_mean(self, z: torch.Tensor, tau: torch.Tensor | None) -> torch.Tensor:
        """``mu_task``: ``tau`` broadcast over points and coordinates, or 0 without task embedding."""
        if not self.cfg.task_embedding:
            return torch.zeros_like(z)
        if tau is None:
            raise ValueError("this flow is task-conditioned: pass tau (B, T)")
        return tau[:, :, None, None].expand_as(z)

    def log_prob(self, x: torch.Tensor, s: torch.Tensor, tau: torch.Tensor | None = None) -> torch.Tensor:
        """``log p(x | s, tau)`` in nats per window, shape ``(B,)``."""
        z, logdet = self(x, s, tau)
        sq = (z - self.prior_mean(z, tau)).pow(2).flatten(1).sum(dim=1)
        return -0.5 * sq - 0.5 * self.event_dim * math.log(2 * math.pi) + logdet

    def nll(self, x: torch.Tensor, s: torch.Tensor, tau: torch.Tensor | None = None) -> torch.Tensor:
        """Negative log-likelihood per dimension (nats / (T*N*2)), shape ``(B,)``: the anomaly score."""
        return -self.log_prob(x, s, tau) / self.event_dim

    def sample(self, s: torch.Tensor, tau: torch.Tensor | None = None) -> torch.Tensor:
        """Windows drawn from the model given the condition (one per row of ``s``)."""
        shape = (s.shape[0], self.cfg.window, self.cfg.num_points, 2)
        z = torch.randn(shape, dtype=s.dtype, device=s.device)
        return self.inverse(z + self.prior_mean(z, self._tau(tau)), s, tau)

"""RCPQNet (paper Sec. 3.3) and the affine coupling it parametrises.

Memory: the conditioning half ``x_b`` (B, T_b, N, 2) feeds two streams, each a per-point MLP, an
average pool over points and a GRU over time:

- dynamic-shape branch: every frame centred on its centroid and divided by its RMS radius;
- positional-residual branch: what that normalisation removed, i.e. each point's raw position together
  with the frame's centroid and log radius.

Both streams' tokens (plus learned token embeddings) go through a Transformer encoder = the memory.
(The MLP's second layer is applied after the pool: it is linear, so this is the same function, cheaper.
The first layer and the pool are :func:`~rcnf_gym.detectors.rcnf.point_pool.pooled_relu_linear`,
whose backward pass runs in cache-sized chunks.)
Query: one token per window frame, ``Linear(robot state) + frame embedding``, modulated by FiLM of the
task embedding ``tau``. Cross-attention(query, memory) -> a mix over tokens -> per point scale and
shift of the other half, with ``log gamma = scale_bound * tanh(.)`` (positive, bounded).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from rcnf_gym.detectors.rcnf.blocks import Block, MultiStreamGRU, apply_linear
from rcnf_gym.detectors.rcnf.config import RCNFConfig
from rcnf_gym.detectors.rcnf.point_pool import pooled_relu_linear


class RCPQNet(nn.Module):
    """``(x_b, s, tau) -> (log_gamma, beta)``, each ``(B, T_t, N, 2)``; ``s`` is the normalised robot state."""

    def __init__(self, cfg: RCNFConfig) -> None:
        super().__init__()
        self.cfg = cfg
        H, T = cfg.hidden, cfg.window
        self.n_b, self.n_t = T // 2, T - T // 2
        self.n_streams = int(cfg.shape_branch) + int(cfg.positional_branch)
        # per-point MLP layer 1 of each branch; layer 2 acts after the pool (it is linear, so they commute)
        self.shape_in = nn.Linear(2, H) if cfg.shape_branch else None
        self.pos_in = nn.Linear(2, H) if cfg.positional_branch else None
        # the positional branch's per-frame inputs (centroid, log radius) enter layer 1 once per frame
        self.pos_frame = nn.Linear(3, H, bias=False) if cfg.positional_branch else None
        self.shape_out = nn.Linear(H, H) if cfg.shape_branch else None
        self.pos_out = nn.Linear(H, H) if cfg.positional_branch else None
        self.gru = MultiStreamGRU(H, self.n_streams)
        self.memory_embed = nn.Parameter(0.02 * torch.randn(self.n_streams * self.n_b, H))
        self.encoder = nn.ModuleList(Block(H, cfg.heads) for _ in range(cfg.encoder_layers))
        self.query_embed = nn.Parameter(0.02 * torch.randn(T, H))
        self.state_proj = nn.Linear(cfg.state_dim, H) if cfg.robot_state else None
        self.film = nn.Linear(T, 2 * H) if cfg.task_embedding else None
        self.cross = Block(H, cfg.heads)
        self.token_mix = nn.Linear(T, self.n_t)
        self.head = nn.Linear(H, cfg.num_points * 4)
        with torch.no_grad():  # start close to the identity map, but with gradients everywhere
            self.head.weight.mul_(1e-2)
            self.head.bias.zero_()

    def memory(self, xb: torch.Tensor) -> torch.Tensor:
        """Memory tokens ``(B, S * T_b, H)`` from the dynamic-shape and positional-residual streams."""
        centre = xb.mean(dim=2, keepdim=True)
        rel = xb - centre
        radius = (rel.square().mean(dim=(2, 3), keepdim=True) + 1e-6).sqrt()
        feats = []
        if self.shape_in is not None:
            pooled = pooled_relu_linear(rel / radius, self.shape_in.weight, self.shape_in.bias)
            feats.append(apply_linear(self.shape_out, pooled))
        if self.pos_in is not None:
            frame = F.linear(torch.cat([centre, radius.log()], dim=-1), self.pos_frame.weight).squeeze(2)
            pooled = pooled_relu_linear(xb, self.pos_in.weight, self.pos_in.bias, frame)
            feats.append(apply_linear(self.pos_out, pooled))
        h = self.gru(torch.cat(feats, dim=-1))  # (B, T_b, S * H), stream i in block i
        tokens = torch.cat(h.chunk(self.n_streams, dim=-1), dim=1) + self.memory_embed
        for block in self.encoder:
            tokens = block(tokens)
        return tokens

    def query(self, s: torch.Tensor, tau: torch.Tensor | None) -> torch.Tensor:
        """Query tokens ``(B, T, H)``: ``Linear(s) + frame embedding``, FiLM-modulated by ``tau``."""
        q = self.query_embed.expand(s.shape[0], -1, -1)
        if self.state_proj is not None:
            q = q + apply_linear(self.state_proj, s)
        if self.film is not None:
            gamma, beta = apply_linear(self.film, tau / self.cfg.radius).unsqueeze(1).chunk(2, dim=-1)
            q = q * (1 + gamma) + beta
        return q

    def forward(
        self, xb: torch.Tensor, s: torch.Tensor, tau: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.cross(self.query(s, tau), self.memory(xb))
        h = apply_linear(self.token_mix, h.transpose(1, 2)).transpose(1, 2)  # (B, T_t, H)
        out = apply_linear(self.head, h).unflatten(-1, (self.cfg.num_points, 2, 2))
        log_gamma = self.cfg.scale_bound * torch.tanh(out[..., 0] / self.cfg.scale_bound)
        return log_gamma, out[..., 1]


class AffineCoupling(nn.Module):
    """``y = [gamma * x_t + beta, x_b]`` with ``x = [x_b, x_t]`` split along time (the paper's order)."""

    def __init__(self, cfg: RCNFConfig) -> None:
        super().__init__()
        self.net = RCPQNet(cfg)
        self.n_b, self.n_t = self.net.n_b, self.net.n_t

    def forward(
        self, x: torch.Tensor, s: torch.Tensor, tau: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        xb, xt = x[:, : self.n_b], x[:, self.n_b :]
        log_gamma, beta = self.net(xb, s, tau)
        y = torch.cat([xt * torch.exp(log_gamma) + beta, xb], dim=1)
        return y, log_gamma.flatten(1).sum(dim=1)

    def inverse(self, y: torch.Tensor, s: torch.Tensor, tau: torch.Tensor | None) -> torch.Tensor:
        yt, xb = y[:, : self.n_t], y[:, self.n_t :]
        log_gamma, beta = self.net(xb, s, tau)
        return torch.cat([xb, (yt - beta) * torch.exp(-log_gamma)], dim=1)

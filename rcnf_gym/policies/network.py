"""The imitation policy's network: observation features -> a chunk of future actions.

:class:`ChunkPolicyNet` is a pure ``nn.Module`` (the training loop is in
:mod:`rcnf_gym.policies.training`). It sees the last ``frames`` frames of what the env observes
(``robot_state`` and the object ``points``, normalised) and a learned embedding of the task, and
predicts the next ``chunk`` actions (action chunking, as ACT and diffusion policies do), by one
of two heads:

- ``"regression"``: the chunk directly (trained with an L1 loss, as ACT);
- ``"flow"``: a conditional flow-matching head (rectified flow, as pi0's action expert): a
  velocity field over the chunk, integrated from Gaussian noise in ``flow_steps`` Euler steps.

>>> import torch
>>> net = ChunkPolicyNet(obs_dim=10, num_tasks=2, chunk=4, action_dim=7, hidden=32, depth=2)
>>> net.predict(torch.zeros(3, 10), torch.tensor([0, 1, 1])).shape
torch.Size([3, 4, 7])
"""

from __future__ import annotations

import math

import torch
from torch import nn

from rcnf_gym.policies.config import HEADS


def mlp(inputs: int, hidden: int, depth: int, outputs: int, dropout: float = 0.0) -> nn.Sequential:
    """``depth`` hidden layers of Linear -> LayerNorm -> GELU (-> Dropout), then a Linear."""
    layers: list[nn.Module] = []
    width = inputs
    for _ in range(depth):
        layers += [nn.Linear(width, hidden), nn.LayerNorm(hidden), nn.GELU()]
        if dropout:
            layers.append(nn.Dropout(dropout))
        width = hidden
    layers.append(nn.Linear(width, outputs))
    return nn.Sequential(*layers)


def time_features(t: torch.Tensor, size: int = 16) -> torch.Tensor:
    """Sinusoidal features of flow time ``t`` in [0, 1], shape ``(B, size)``."""
    freqs = torch.exp(torch.linspace(0.0, math.log(100.0), size // 2, device=t.device, dtype=t.dtype))
    angles = t[:, None] * freqs[None] * math.pi
    return torch.cat([angles.sin(), angles.cos()], dim=1)


class ChunkPolicyNet(nn.Module):
    """Observation features ``(B, obs_dim)`` and task indices ``(B,)`` -> ``(B, chunk, action_dim)``."""

    def __init__(
        self,
        obs_dim: int,
        num_tasks: int,
        chunk: int = 16,
        action_dim: int = 7,
        hidden: int = 512,
        depth: int = 3,
        task_dim: int = 32,
        head: str = "regression",
        flow_steps: int = 10,
        dropout: float = 0.1,
    ) -> None:
        super().__init__()
        if head not in HEADS:
            raise ValueError(f"head={head!r}; expected one of {list(HEADS)}")
        self.chunk, self.action_dim, self.head, self.flow_steps = chunk, action_dim, head, flow_steps
        self.task_embedding = nn.Embedding(num_tasks, task_dim)
        self.trunk = mlp(obs_dim + task_dim, hidden, depth - 1, hidden, dropout)
        out = chunk * action_dim
        if head == "regression":
            self.decoder = nn.Sequential(nn.GELU(), nn.Linear(hidden, out))
        else:
            self.decoder = mlp(hidden + out + 16, hidden, 2, out)

    def features(self, obs: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        return self.trunk(torch.cat([obs, self.task_embedding(task)], dim=1))

    def velocity(self, feat: torch.Tensor, noisy: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """The flow head's velocity at chunk ``noisy`` ``(B, chunk*action_dim)`` and time ``t``."""
        return self.decoder(torch.cat([feat, noisy, time_features(t)], dim=1))

    def loss(self, obs: torch.Tensor, task: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """The training loss for target chunks ``actions`` ``(B, chunk, action_dim)``."""
        feat = self.features(obs, task)
        target = actions.flatten(1)
        if self.head == "regression":
            return (self.decoder(feat) - target).abs().mean()
        noise = torch.randn_like(target)
        t = torch.rand(len(target), device=target.device, dtype=target.dtype)
        noisy = (1 - t[:, None]) * noise + t[:, None] * target
        return (self.velocity(feat, noisy, t) - (target - noise)).square().mean()

    @torch.no_grad()
    def predict(
        self, obs: torch.Tensor, task: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """The action chunks for a batch of observations (the flow head draws its start noise
        from ``generator``, so a seeded generator gives the same chunks)."""
        feat = self.features(obs, task)
        if self.head == "regression":
            out = self.decoder(feat)
        else:
            shape = (len(feat), self.chunk * self.action_dim)
            out = torch.randn(shape, generator=generator, device=feat.device, dtype=feat.dtype)
            dt = 1.0 / self.flow_steps
            for k in range(self.flow_steps):
                t = torch.full((len(feat),), k * dt, device=feat.device, dtype=feat.dtype)
                out = out + dt * self.velocity(feat, out, t)
        return out.view(len(feat), self.chunk, self.action_dim)

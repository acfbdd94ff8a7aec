"""The policy's settings, apart from torch: what it is (:class:`PolicyConfig`) and how it is
trained (:class:`PolicyTraining`), so the CLI can show their defaults without importing torch.

>>> PolicyConfig().head, PolicyConfig(head="flow").chunk
('regression', 16)
>>> PolicyConfig(execute=20)
Traceback (most recent call last):
...
ValueError: execute=20 > chunk=16; a policy acts on its chunk's actions only
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

HEADS = ("regression", "flow")


@dataclass(frozen=True)
class PolicyConfig:
    """What the policy is: its inputs (``frames`` frames ``gap`` steps apart), its chunk, its
    network, and how it acts (``execute`` actions of each chunk before it predicts the next)."""

    frames: int = 2
    gap: int = 4
    chunk: int = 16
    execute: int = 8
    hidden: int = 512
    depth: int = 3
    task_dim: int = 32
    head: str = "regression"
    flow_steps: int = 10
    dropout: float = 0.1
    obs_noise: float = 0.05  # Gaussian noise on the normalised features while training

    def __post_init__(self) -> None:
        if self.head not in HEADS:
            raise ValueError(f"head={self.head!r}; expected one of {list(HEADS)}")
        for name in ("frames", "gap", "chunk", "execute", "hidden", "depth", "task_dim", "flow_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}={value!r}; expected an integer >= 1")
        if self.execute > self.chunk:
            raise ValueError(
                f"execute={self.execute} > chunk={self.chunk}; a policy acts on its chunk's actions only"
            )
        if not 0 <= self.dropout < 1 or self.obs_noise < 0:
            raise ValueError(
                f"dropout={self.dropout}, obs_noise={self.obs_noise}; expected 0 <= dropout < 1, obs_noise >= 0"
            )

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> PolicyConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown policy settings {unknown}; expected some of {sorted(known)}")
        return cls(**values)


@dataclass(frozen=True)
class PolicyTraining:
    """How to train: epochs, batch size, learning rate, weight decay, seed, device."""

    epochs: int = 40
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0
    device: str = "cpu"

"""Task embeddings: one point per task on a T-dimensional hypersphere of radius R (paper supp. A).

Points are placed one at a time: each new point maximises its smallest distance to the points already
placed (projected gradient ascent on a soft minimum, from the +-axes first, then from seeded random
starts). This is deterministic, works for any number of tasks, and adding tasks never moves existing
ones. Up to 2T tasks it gives the cross-polytope (+-R e_i), the paper's own T = 3, 6-task example.

>>> sphere_points(3, 3).round(6).tolist()
[[5.0, 0.0, 0.0], [-5.0, 0.0, 0.0], [0.0, 5.0, 0.0]]
>>> v = TaskVocabulary.build(["pick_book", "open_drawer"], {"pick_book": "pick up the book"}, dim=12)
>>> v.index("pick up the book"), v.resolve("open_drawer")
(0, 'open_drawer')
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np


def _place(existing: np.ndarray, dim: int, k: int, starts: int = 16, iters: int = 300) -> np.ndarray:
    """The unit vector farthest (in min distance) from the unit vectors ``existing``."""
    if len(existing) == 0:
        return np.eye(dim)[0]
    axes = np.concatenate([np.eye(dim)[:, None], -np.eye(dim)[:, None]], axis=1).reshape(2 * dim, dim)
    rng = np.random.default_rng([0x5EED, dim, k])
    cand = np.concatenate([axes, rng.standard_normal((starts, dim))])
    cand /= np.linalg.norm(cand, axis=1, keepdims=True)
    beta = 20.0
    for _ in range(iters):
        diff = cand[:, None, :] - existing[None, :, :]  # (C, E, dim)
        d = np.linalg.norm(diff, axis=-1) + 1e-12
        w = np.exp(-beta * (d - d.min(axis=1, keepdims=True)))
        w /= w.sum(axis=1, keepdims=True)
        grad = (w[..., None] * diff / d[..., None]).sum(axis=1)  # ascent direction of the soft-min
        grad -= (grad * cand).sum(axis=1, keepdims=True) * cand  # tangent part
        cand = cand + 0.05 * grad
        cand /= np.linalg.norm(cand, axis=1, keepdims=True)
    mind = np.linalg.norm(cand[:, None, :] - existing[None], axis=-1).min(axis=1)
    best = np.flatnonzero(mind >= mind.max() - 1e-9)[0]  # ties: the earliest candidate (axes first)
    return cand[best]


def sphere_points(n: int, dim: int, radius: float = 5.0, existing: np.ndarray | None = None) -> np.ndarray:
    """``n`` points on the radius-``radius`` sphere in R^dim; the first ``len(existing)`` are ``existing``."""
    pts = np.zeros((0, dim)) if existing is None else np.asarray(existing, dtype=np.float64) / radius
    if pts.ndim != 2 or pts.shape[1] != dim:
        raise ValueError(f"existing points must have shape (k, {dim}); got {pts.shape}")
    if n < len(pts):
        raise ValueError(f"asked for {n} points but {len(pts)} already exist")
    for k in range(len(pts), n):
        pts = np.concatenate([pts, _place(pts, dim, k)[None]])
    return pts * radius


def _norm(text: str) -> str:
    return " ".join(text.replace("_", " ").lower().split())


class TaskVocabulary:
    """Task keys, their language prompts and their sphere embeddings, in a fixed order."""

    def __init__(
        self, keys: Sequence[str], prompts: Mapping[str, str], embeddings: np.ndarray, radius: float
    ):
        self.keys = [str(k) for k in keys]
        self.prompts = {str(k): str(v) for k, v in prompts.items()}
        self.embeddings = np.asarray(embeddings, dtype=np.float64)
        self.radius = float(radius)
        if len(set(self.keys)) != len(self.keys):
            raise ValueError(f"task keys must be unique; got {self.keys}")
        if self.embeddings.shape[0] != len(self.keys):
            raise ValueError(f"{len(self.keys)} keys but {self.embeddings.shape[0]} embeddings")
        self._lookup: dict[str, int] = {}
        for i, key in enumerate(self.keys):
            for name in (key, self.prompts.get(key)):
                if name is not None:
                    self._lookup.setdefault(name, i)
                    self._lookup.setdefault(_norm(name), i)

    @classmethod
    def build(
        cls, keys: Sequence[str], prompts: Mapping[str, str] | None = None, dim: int = 12, radius: float = 5.0
    ) -> TaskVocabulary:
        """A vocabulary of ``keys`` with embeddings placed by :func:`sphere_points`."""
        keys = list(dict.fromkeys(str(k) for k in keys))
        return cls(keys, dict(prompts or {}), sphere_points(len(keys), dim, radius), radius)

    def extend(self, keys: Sequence[str], prompts: Mapping[str, str] | None = None) -> TaskVocabulary:
        """A vocabulary with ``keys`` added after the existing ones (whose embeddings do not move)."""
        new = [k for k in dict.fromkeys(str(k) for k in keys) if k not in self.keys]
        emb = sphere_points(len(self.keys) + len(new), self.dim, self.radius, existing=self.embeddings)
        return TaskVocabulary(self.keys + new, {**self.prompts, **(prompts or {})}, emb, self.radius)

    @property
    def dim(self) -> int:
        return self.embeddings.shape[1]

    def __len__(self) -> int:
        return len(self.keys)

    def index(self, task: str) -> int:
        """Position of ``task``: a task key or its prompt (also matched ignoring case and ``_``/spaces)."""
        i = self._lookup.get(task)
        if i is None:
            i = self._lookup.get(_norm(str(task)))
        if i is None:
            raise KeyError(f"unknown task {task!r}; this detector knows the tasks {self.keys}")
        return i

    def resolve(self, task: str) -> str:
        """The task key of ``task`` (a key or a prompt)."""
        return self.keys[self.index(task)]

    def embed(self, tasks: Sequence[str]) -> np.ndarray:
        """``(B, dim)`` embeddings of ``tasks``."""
        return self.embeddings[[self.index(t) for t in tasks]]

    def to_dict(self) -> dict[str, Any]:
        return {
            "keys": list(self.keys),
            "prompts": dict(self.prompts),
            "embeddings": self.embeddings.tolist(),
            "radius": self.radius,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TaskVocabulary:
        return cls(d["keys"], d["prompts"], np.asarray(d["embeddings"], dtype=np.float64), d["radius"])

"""RC-NF model configuration and the paper's ablations (Table 2).

>>> RCNFConfig.ablation("no_robot_state").robot_state
False
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from rcnf_gym.data.windows import DEFAULT_NUM_POINTS, DEFAULT_WINDOW, ROBOT_STATE_DIM

ABLATIONS: dict[str, dict[str, bool]] = {
    "full": {},
    "no_task_embedding": {"task_embedding": False},
    "no_robot_state": {"robot_state": False},
    "no_positional_branch": {"positional_branch": False},
    "no_shape_branch": {"shape_branch": False},
}
"""Table 2 rows: without task embedding (prior N(0, I), no FiLM), without robot state (queries are
learned per-frame tokens), without the positional-residual branch, without the dynamic-shape branch."""


@dataclass(frozen=True)
class RCNFConfig:
    """Sizes and switches of the flow.

    The paper fixes ``window`` T = 12, ``flow_steps`` K = 12 and ``radius`` R = 5; the hidden sizes are
    ours, chosen so one window scores in a few milliseconds on one CPU core
    (``benchmarks/detector_speed.py`` measures it).
    """

    window: int = DEFAULT_WINDOW
    num_points: int = DEFAULT_NUM_POINTS
    state_dim: int = ROBOT_STATE_DIM
    flow_steps: int = 12
    hidden: int = 32
    heads: int = 2
    encoder_layers: int = 1
    scale_bound: float = 2.0
    """log-scale of each coupling is ``scale_bound * tanh(.)``: positive, bounded scale."""
    radius: float = 5.0
    task_embedding: bool = True
    robot_state: bool = True
    positional_branch: bool = True
    shape_branch: bool = True

    def __post_init__(self) -> None:
        if self.window < 2:
            raise ValueError(f"window must be >= 2 to split along time; got {self.window}")
        for name in ("num_points", "state_dim", "flow_steps", "hidden", "heads", "encoder_layers"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1; got {getattr(self, name)}")
        if self.hidden % self.heads:
            raise ValueError(f"hidden ({self.hidden}) must be divisible by heads ({self.heads})")
        if not (self.shape_branch or self.positional_branch):
            raise ValueError("at least one of shape_branch and positional_branch must be on")
        if self.scale_bound <= 0 or self.radius <= 0:
            raise ValueError(f"scale_bound and radius must be > 0; got {self.scale_bound}, {self.radius}")

    @classmethod
    def ablation(cls, name: str, **kw: Any) -> RCNFConfig:
        """The config of one Table 2 row (``full`` is the whole model); ``kw`` overrides sizes."""
        if name not in ABLATIONS:
            raise ValueError(f"unknown ablation {name!r}; choose from {list(ABLATIONS)}")
        return cls(**{**ABLATIONS[name], **kw})

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RCNFConfig:
        """Rebuild from :meth:`to_dict`; unknown keys (a newer writer) raise a clear error."""
        known = {f.name for f in fields(cls)}
        extra = sorted(set(d) - known)
        if extra:
            raise ValueError(f"RCNFConfig does not know {extra}; it was written by a newer rcnf-gym")
        return cls(**d)

    def replace(self, **kw: Any) -> RCNFConfig:
        return replace(self, **kw)

    def differences(self, other: RCNFConfig) -> dict[str, tuple[Any, Any]]:
        """The fields where ``self`` and ``other`` differ: name -> (self's, other's).

        >>> RCNFConfig(hidden=64).differences(RCNFConfig())
        {'hidden': (64, 32)}
        """
        mine, theirs = self.to_dict(), other.to_dict()
        return {k: (v, theirs[k]) for k, v in mine.items() if theirs[k] != v}


def refuse_other_config(requested: RCNFConfig, saved: RCNFConfig, where: str) -> None:
    """Raise if resuming from ``where`` would silently swap ``requested`` for a different ``saved``."""
    changed = requested.differences(saved)
    if changed:
        said = ", ".join(f"{k}={a!r} (saved: {b!r})" for k, (a, b) in changed.items())
        raise ValueError(
            f"cannot resume from {where!r}: it was trained with another config; this run asks for {said}. "
            "Pass the saved options, or train into another out directory"
        )

"""FailDetect (logpZO) model configuration.

>>> cfg = FailDetectConfig(window=12, num_points=64)
>>> cfg.input_dim, cfg.padded_window
(144, 12)
>>> FailDetectConfig(window=6, num_points=8).padded_window  # padded up to a multiple of 4
8
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from rcnf_gym.data.windows import DEFAULT_NUM_POINTS, DEFAULT_WINDOW, ROBOT_STATE_DIM


@dataclass(frozen=True)
class FailDetectConfig:
    """Sizes of the velocity field and of its (entangled) input.

    The input of frame ``k`` is ``concat(points[k].ravel(), robot_state[k])`` (``2N + 16`` channels,
    each standardised with the training data's mean/std), over the window's ``T`` frames. FailDetect's
    own U-Net has ``down_dims=(256, 512, 1024)`` and a 128-d step embedding; ours are 8x and 4x
    narrower so that training costs well under RC-NF's per window on a CPU. ``time_scale`` = 100 maps
    flow time ``t`` in [0, 1] to the U-Net's integer step, as the official code does.
    ``task_dim`` > 0 adds a learned task embedding to the U-Net's global condition (our addition:
    FailDetect conditions on the observation only); ``task_dim=0`` is the observation-only original.
    """

    window: int = DEFAULT_WINDOW
    num_points: int = DEFAULT_NUM_POINTS
    state_dim: int = ROBOT_STATE_DIM
    down_dims: tuple[int, ...] = (32, 64, 128)
    step_embed_dim: int = 32
    kernel_size: int = 5
    n_groups: int = 8
    task_dim: int = 16
    time_scale: int = 100

    def __post_init__(self) -> None:
        object.__setattr__(self, "down_dims", tuple(int(d) for d in self.down_dims))
        for name in ("window", "num_points", "state_dim", "step_embed_dim", "kernel_size", "n_groups"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1; got {getattr(self, name)}")
        if not self.down_dims or any(d % self.n_groups for d in self.down_dims):
            raise ValueError(
                f"down_dims must be non-empty multiples of n_groups={self.n_groups}; got {self.down_dims}"
            )
        if self.task_dim < 0 or self.time_scale < 1:
            raise ValueError(
                f"need task_dim >= 0 and time_scale >= 1; got {self.task_dim}, {self.time_scale}"
            )

    @property
    def input_dim(self) -> int:
        """Channels per frame: ``2N`` point coordinates + the robot state."""
        return 2 * self.num_points + self.state_dim

    @property
    def padded_window(self) -> int:
        """``T`` rounded up to the U-Net's length multiple (frames past ``T`` are zeros)."""
        m = 2 ** (len(self.down_dims) - 1)
        return -(-self.window // m) * m

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["down_dims"] = list(self.down_dims)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FailDetectConfig:
        """Rebuild from :meth:`to_dict`; unknown keys (a newer writer) raise a clear error."""
        extra = sorted(set(d) - {f.name for f in fields(cls)})
        if extra:
            raise ValueError(f"FailDetectConfig does not know {extra}; it was written by a newer rcnf-gym")
        return cls(**d)

    def replace(self, **kw: Any) -> FailDetectConfig:
        return replace(self, **kw)

"""Input checks every robot env shares: reset options, the init-state id, actions.

Each raises a ``ValueError`` that names the bad value and what was expected.

>>> checked_init_state_id({"init_state_id": 3}, 50, np.random.default_rng(0))
3
>>> checked_action([0.5, 0, 0, 1], 4, "(dx, dy, dz, gripper)").tolist()
[0.5, 0.0, 0.0, 1.0]
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def checked_init_state_id(options: dict | None, count: int, np_random: np.random.Generator) -> int:
    """The reset's init-state id: ``options["init_state_id"]`` if given, else drawn from ``np_random``.
    Unknown option keys are refused."""
    options = dict(options or {})
    unknown = sorted(set(options) - {"init_state_id"})
    if unknown:
        raise ValueError(f"unknown reset options {unknown}; expected keys among ['init_state_id']")
    value = options.get("init_state_id")
    if value is None:
        return int(np_random.integers(count))
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"init_state_id={value!r}; expected an int in [0, {count})")
    if not 0 <= int(value) < count:
        raise ValueError(f"init_state_id={value}; expected an int in [0, {count})")
    return int(value)


def checked_action(action: Sequence[float] | np.ndarray, dim: int, meaning: str) -> np.ndarray:
    """``action`` as a finite float64 vector of ``dim`` entries, clipped to [-1, 1]."""
    act = np.asarray(action, dtype=np.float64)
    if act.shape != (dim,):
        raise ValueError(f"action of shape {act.shape}; expected ({dim},) = {meaning}")
    if not np.all(np.isfinite(act)):
        raise ValueError(f"action {act.tolist()} has NaN or inf; expected finite values in [-1, 1]")
    return np.clip(act, -1.0, 1.0)

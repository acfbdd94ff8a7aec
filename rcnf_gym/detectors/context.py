"""The context monitor: a k-NN over what a short window and a longer context show together.

RC-NF and the feature baselines judge one 12-frame window (0.6 s). A stall, a slow drift or a
missed step shows only over a longer stretch: during a 40-step freeze every 12-frame window looks
like one of the expert's normal pauses. :class:`ContextKNNDetector` keeps a longer window (``window``
frames, 144 by default: 7.2 s) and scores the mean distance to the ``k`` nearest normal windows of
the task in a feature space of two parts (:func:`context_features`):

- **the short window** (its last ``short_window`` frames): the k-NN baseline's features
  (:func:`~rcnf_gym.detectors.baselines.window_features`: the points and robot state now, the
  points' motion frame by frame);
- **the context**, over each of the scales ``short_window``, ``window // 2`` and ``window``: how far
  the end effector moved (net displacement 3, path length 1), how much it turned (1), how the gripper
  opening changed (1), how far the objects' mean point moved (net 2, path 1), and how many frames
  the arm has been still (the end effector moved less than ``still_step`` metres and turned less than
  0.01 rad a step; capped at the window).

Features are standardised on the training windows; the context columns are then multiplied by
``context_weight`` (chosen on the validation benchmark), so that they count as much as the short
window's many columns. Training and calibration windows start padded (frames before 0 repeat frame 0),
as the monitor sees an episode's first frames, so a monitor may alarm from the short window's last
frame on (``warmup = short_window - 1``) rather than wait for the whole context. Thresholds are the
project's static per-task ones.

>>> import numpy as np
>>> from rcnf_gym.data.windows import ArrayWindowDataset
>>> rng = np.random.default_rng(0)
>>> moving = np.cumsum(np.full((30, 8, 16), 0.004), axis=1) + rng.normal(0, 1e-4, (30, 8, 16))
>>> ds = ArrayWindowDataset(rng.normal(0, 0.01, (30, 8, 3, 2)), moving, ["a"] * 30)
>>> det = ContextKNNDetector(window=8, short_window=4, k=3).fit(ds)
>>> stalled = {**ds.get_batch([0]), "robot_state": np.repeat(moving[:1, -1:], 8, axis=1)}
>>> bool(det.score(stalled)[0] > det.score(ds.get_batch([0]))[0])
True
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from rcnf_gym.constants import WINDOW
from rcnf_gym.detectors.baselines import KNNDetector, as_numpy, window_features
from rcnf_gym.errors import BadValueError

EEF = slice(9, 12)
QUAT = slice(12, 16)
GRIPPER = slice(7, 9)
STILL_TURN = 0.01
"""Radians a step below which the end effector counts as not turning (with ``still_step``)."""

CONTEXT_DEFAULTS = {
    "window": 12 * WINDOW,
    "short_window": WINDOW,
    "k": 5,
    "max_reference": 5000,
    "context_weight": 2.0,
    "still_step": 0.0015,
}
"""The context monitor's settings (:class:`ContextKNNDetector`'s defaults): ``window`` (144 frames,
7.2 s) and ``context_weight`` chosen on the extended suite's validation benchmark
(``experiments/context_monitor.toml``)."""


def context_scales(window: int, short_window: int) -> tuple[int, ...]:
    """The frame spans the context is measured over.

    >>> context_scales(48, 12)
    (12, 24, 48)
    """
    return tuple(sorted({short_window, max(window // 2, 2), window}))


def _turn(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Rotation angle between unit quaternions ``q`` and ``r`` (..., 4), in radians."""
    dot = np.abs(np.sum(q * r, axis=-1)) / (np.linalg.norm(q, axis=-1) * np.linalg.norm(r, axis=-1) + 1e-12)
    return 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))


def still_frames(robot_state: np.ndarray, still_step: float) -> np.ndarray:
    """``(B,)``: how many of each window's last steps the arm was still (moved less than
    ``still_step`` metres and turned less than :data:`STILL_TURN` a step), counted back from its last
    frame.

    >>> rs = np.zeros((1, 5, 16)); rs[..., 15] = 1.0; rs[0, 0, 9] = -0.1  # one step, then still
    >>> still_frames(rs, 0.001).tolist()
    [3.0]
    """
    eef = robot_state[..., EEF]
    return _still_frames(np.linalg.norm(np.diff(eef, axis=1), axis=-1), robot_state[..., QUAT], still_step)


def _still_frames(step: np.ndarray, quat: np.ndarray, still_step: float) -> np.ndarray:
    """:func:`still_frames` from the end effector's ``(B, T-1)`` step lengths and ``(B, T, 4)``
    orientations."""
    turn = _turn(quat[:, 1:], quat[:, :-1])
    moving = (step >= still_step) | (turn >= STILL_TURN)  # (B, T-1)
    # steps since the last moving one (all of them if none moved)
    last = np.where(moving.any(axis=1), moving.shape[1] - 1 - np.argmax(moving[:, ::-1], axis=1), -1)
    return (moving.shape[1] - 1 - last).astype(np.float64)


def point_mean(points: np.ndarray) -> np.ndarray:
    """``(..., 2)``: the mean of ``(..., N, 2)`` points, as one matrix product (NumPy's mean over a
    middle axis is several times slower at a monitor's batch of one).

    >>> point_mean(np.array([[[0.0, 1.0], [2.0, 3.0]]])).tolist()
    [[1.0, 2.0]]
    """
    n = points.shape[-2]
    return np.swapaxes(points, -1, -2) @ np.full(n, 1.0 / n)


def context_features(
    batch: Mapping[str, Any], short_window: int, still_step: float
) -> tuple[np.ndarray, int]:
    """The ``(B, D)`` features of a window batch and how many of the first columns are the short
    window's (the rest are the context)."""
    pts, rs = as_numpy(batch["points"]), as_numpy(batch["robot_state"])
    window = pts.shape[1]
    short = window_features({"points": pts[:, -short_window:], "robot_state": rs[:, -short_window:]})
    eef, quat, grip = rs[..., EEF], rs[..., QUAT], rs[..., GRIPPER].sum(axis=-1)
    centre = point_mean(pts)  # (B, T, 2): the objects' mean point
    # per-step lengths, once for every scale: a span's path length sums its last span - 1 steps
    eef_step = np.linalg.norm(np.diff(eef, axis=1), axis=-1)
    centre_step = np.linalg.norm(np.diff(centre, axis=1), axis=-1)
    columns = []
    for span in context_scales(window, short_window):
        columns += [
            eef[:, -1] - eef[:, -span],
            eef_step[:, window - span :].sum(axis=1, keepdims=True),
            _turn(quat[:, -1], quat[:, -span])[:, None],
            (grip[:, -1] - grip[:, -span])[:, None],
            centre[:, -1] - centre[:, -span],
            centre_step[:, window - span :].sum(axis=1, keepdims=True),
        ]
    columns.append(_still_frames(eef_step, quat, still_step)[:, None])
    return np.concatenate([short, *columns], axis=1), short.shape[1]


class ContextKNNDetector(KNNDetector):
    """Mean distance to the ``k`` nearest normal windows of the task, over the short window's
    features and the longer context's (see the module)."""

    kind = "context"
    params = ("k", "max_reference", "short_window", "context_weight", "still_step")
    pad_start: ClassVar[bool] = True
    """Train and calibrate on windows padded at the episode start (what a monitor scores there)."""

    def __init__(
        self,
        window: int = CONTEXT_DEFAULTS["window"],
        short_window: int = CONTEXT_DEFAULTS["short_window"],
        k: int = CONTEXT_DEFAULTS["k"],
        max_reference: int = CONTEXT_DEFAULTS["max_reference"],
        context_weight: float = CONTEXT_DEFAULTS["context_weight"],
        still_step: float = CONTEXT_DEFAULTS["still_step"],
        seed: int = 0,
    ) -> None:
        super().__init__(k=k, max_reference=max_reference, seed=seed)
        for name, value, low in (("window", window, 3), ("short_window", short_window, 2)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
                raise BadValueError(name, value, f"an int >= {low} (frames)")
        if short_window > window:
            raise BadValueError("short_window", short_window, f"at most window={window} frames")
        for name, value in (("context_weight", context_weight), ("still_step", still_step)):
            if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
                raise BadValueError(name, value, "a number > 0")
        self.window = int(window)
        self.short_window = int(short_window)
        self.context_weight = float(context_weight)
        self.still_step = float(still_step)

    def _check_window(self, length: int) -> None:
        if length != self.window:
            raise BadValueError(
                "training window length",
                length,
                f"the detector's window={self.window} frames (cut the windows at its window)",
            )

    @property
    def warmup(self) -> int:
        """Frames before an episode's first alarm: the short window's (its thresholds are set on
        windows padded at the start, so the longer context need not be full)."""
        return self.short_window - 1

    @property
    def short_columns(self) -> int:
        """How many of the first feature columns are the short window's."""
        return 2 * int(self.num_points) + 16 + 2 * (self.short_window - 1)

    def features(self, batch: Mapping[str, Any]) -> np.ndarray:
        return context_features(batch, self.short_window, self.still_step)[0]

    def standardised(self, feats: np.ndarray) -> np.ndarray:
        z = super().standardised(feats)
        z[:, self.short_columns :] *= self.context_weight
        return z

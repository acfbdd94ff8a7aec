"""The numbers the whole pipeline agrees on, defined once.

- :data:`HORIZON`: actions per LIBERO-10 episode at most (lerobot's and OpenVLA's libero_10
  horizon): the registered envs' ``TimeLimit``, the experts' budget, live evaluation's default.
- :data:`NUM_POINTS`: N, the image points per frame (split over the task's objects of interest).
- :data:`WINDOW`: T, the frames in a detector's sliding window (the paper's T = 12).

>>> from rcnf_gym.constants import HORIZON, NUM_POINTS, WINDOW
>>> HORIZON, NUM_POINTS, WINDOW
(520, 64, 12)
"""

from __future__ import annotations

HORIZON = 520
NUM_POINTS = 64
WINDOW = 12

__all__ = ["HORIZON", "NUM_POINTS", "WINDOW"]

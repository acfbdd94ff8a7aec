"""Camera matrices and projection of world points to normalised image coordinates.

Convention used everywhere in rcnf-gym: an image is upright (row 0 at the top), and a point is
``(x, y)`` with ``x = 2 * u / W - 1`` (u the column, from the left) and ``y = 2 * v / H - 1``
(v the row, from the top), so both lie in [-1, 1] inside the image.
"""

from __future__ import annotations

import numpy as np


def camera_transform(sim, camera_name: str, height: int, width: int) -> np.ndarray:
    """The 4x4 world-to-pixel matrix of a MuJoCo camera (robosuite's intrinsics times extrinsics)."""
    from robosuite.utils.camera_utils import get_camera_transform_matrix

    return np.asarray(get_camera_transform_matrix(sim, camera_name, height, width), dtype=np.float64)


def project_to_pixels(points_world: np.ndarray, transform: np.ndarray) -> np.ndarray:
    """Project ``(..., 3)`` world points to continuous ``(..., 2)`` pixel ``(u, v)`` of the upright image.

    robosuite's matrix already counts rows from the top of the upright (row-flipped) render;
    checked in the tests against segmentation masks.
    """
    pts = np.asarray(points_world, dtype=np.float64)
    homog = pts @ transform[:3, :3].T + transform[:3, 3]
    depth = homog[..., 2:3]
    depth = np.where(np.abs(depth) < 1e-9, 1e-9, depth)
    u = homog[..., 0:1] / depth
    v = homog[..., 1:2] / depth
    return np.concatenate([u, v], axis=-1)


def pixels_to_normalised(pixels: np.ndarray, height: int, width: int) -> np.ndarray:
    """Map pixel ``(u, v)`` (pixel centres at ``i + 0.5``) to [-1, 1].

    >>> pixels_to_normalised(np.array([[0.0, 64.0], [128.0, 128.0]]), 128, 128).tolist()
    [[-1.0, 0.0], [1.0, 1.0]]
    """
    u = pixels[..., 0] / width * 2.0 - 1.0
    v = pixels[..., 1] / height * 2.0 - 1.0
    return np.stack([u, v], axis=-1)


def depth_in_front(points_world: np.ndarray, transform: np.ndarray) -> np.ndarray:
    """True where a world point lies in front of the camera."""
    pts = np.asarray(points_world, dtype=np.float64)
    return (pts @ transform[2, :3] + transform[2, 3]) > 0

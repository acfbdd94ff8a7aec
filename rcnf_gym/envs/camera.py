"""Camera matrices and projection of world points to normalised image coordinates.

Convention used everywhere in rcnf-gym: an image is upright (row 0 at the top), and a point is
``(x, y)`` with ``x = 2 * u / W - 1`` (u the column, from the left) and ``y = 2 * v / H - 1``
(v the row, from the top), so both lie in [-1, 1] inside the image.
"""

from __future__ import annotations

import numpy as np


def raw_model_data(sim):
    """The raw ``(MjModel, MjData)`` of a robosuite ``MjSim`` or of anything with ``model``/``data``."""
    model = getattr(sim.model, "_model", sim.model)
    data = getattr(sim.data, "_data", sim.data)
    return model, data


def camera_transform(sim, camera_name: str, height: int, width: int) -> np.ndarray:
    """The 4x4 world-to-pixel matrix of a MuJoCo camera (``sim``: robosuite's ``MjSim`` or any
    object with raw ``model`` and ``data``); see :func:`mujoco_camera_transform`."""
    model, data = raw_model_data(sim)
    return mujoco_camera_transform(model, data, camera_name, height, width)


def mujoco_camera_transform(model, data, camera_name: str, height: int, width: int) -> np.ndarray:
    """The 4x4 world-to-pixel matrix of a named camera from raw MuJoCo ``model``/``data``.

    robosuite's recipe (``get_camera_transform_matrix``: pinhole intrinsics from ``cam_fovy`` times
    the inverse camera pose, with MuJoCo's camera looking down its -z axis), written on plain MuJoCo
    so that every robot family (LIBERO, gymnasium-robotics) projects its points the same way.
    """
    import mujoco

    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera_name)
    if cam < 0:
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, c) for c in range(model.ncam)]
        raise ValueError(f"camera_name={camera_name!r} not in the model; expected one of {names}")
    f = 0.5 * height / np.tan(float(model.cam_fovy[cam]) * np.pi / 360.0)
    intrinsics = np.array([[f, 0, width / 2, 0], [0, f, height / 2, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    pose = np.eye(4)
    pose[:3, :3] = np.asarray(data.cam_xmat[cam]).reshape(3, 3)
    pose[:3, 3] = data.cam_xpos[cam]
    pose = pose @ np.diag([1.0, -1.0, -1.0, 1.0])  # camera axes: x right, y down, z forward
    return intrinsics @ np.linalg.inv(pose)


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

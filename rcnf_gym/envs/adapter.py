"""The adapter interface: what the anomaly, monitor and recovery wrappers need from a robot env.

Every robot family (LIBERO's :class:`~rcnf_gym.envs.libero_env.LiberoEnv`, gymnasium-robotics'
Fetch in :class:`~rcnf_gym.envs.fetch_env.FetchPickPlaceEnv`) implements
:class:`RobotSceneAdapter` on its unwrapped env, and the wrappers reach the scene only through it.
A new env joins by implementing the same methods (see the README, "Adapting a new env"):

- observations ``{"robot_state": (16,), "points": (N, 2)}`` with the robot-state layout
  :data:`ROBOT_STATE_LAYOUT` (the eef position at ``[9:12]``), points in [-1, 1] image coordinates;
- ``info["object_poses"]`` (name -> ``(x, y, z, qx, qy, qz, qw)``) and ``info["is_success"]``;
- the handles below: MuJoCo model and data, the objects a gripper can hold and their collision
  geoms, the finger geoms (friction), the gripper's action entry, a position controller, the
  camera and the simulator state (for rollback).

>>> from rcnf_gym.envs.adapter import ROBOT_STATE_LAYOUT
>>> ROBOT_STATE_LAYOUT["eef_pos"]
slice(9, 12, None)
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

ROBOT_STATE_DIM = 16
ROBOT_STATE_LAYOUT = {
    "joint_pos": slice(0, 7),  # the arm's 7 joints
    "gripper_qpos": slice(7, 9),  # the two finger joints
    "eef_pos": slice(9, 12),  # grip site, world frame (m)
    "eef_quat": slice(12, 16),  # grip site orientation, xyzw
}


@runtime_checkable
class RobotSceneAdapter(Protocol):
    """The scene handles a robot env gives the wrappers (implemented on the unwrapped env)."""

    @property
    def mj_model(self) -> Any:
        """The raw ``mujoco.MjModel``."""

    @property
    def mj_data(self) -> Any:
        """The raw ``mujoco.MjData``."""

    def movable_objects(self) -> list[str]:
        """Objects of interest a gripper can hold (names as in ``info["object_poses"]``)."""

    def object_geoms(self, name: str) -> np.ndarray:
        """Collision geom ids of a movable object."""

    def finger_geoms(self) -> tuple[np.ndarray, np.ndarray]:
        """Geom ids of the fingers' collision geoms and the side (1 or 2) each belongs to."""

    def gripper_closing(self, action: np.ndarray) -> bool:
        """Whether ``action`` commands the gripper closed."""

    def open_gripper(self, action: np.ndarray) -> np.ndarray:
        """A copy of ``action`` with the gripper commanded fully open."""

    def reach_action(self, obs: dict, target: np.ndarray, close: bool, max_speed: float = 1.0) -> np.ndarray:
        """An action moving the eef towards ``target`` (world xyz, or xyz + quaternion xyzw where the
        robot can turn its hand) with the gripper closed or open, at most ``max_speed`` per axis."""

    def camera_matrix(self) -> np.ndarray:
        """The 4x4 world-to-pixel matrix of the camera the points come from (see
        :func:`~rcnf_gym.envs.camera.project_to_pixels`)."""

    def get_sim_state(self) -> np.ndarray:
        """The simulator state as a flat array (what rollback and episode replay restore)."""

    def set_sim_state(self, state: np.ndarray) -> None:
        """Restore a state from :meth:`get_sim_state`."""


def adapter_for(env) -> RobotSceneAdapter:
    """The :class:`RobotSceneAdapter` behind ``env`` (its unwrapped env), or a clear error."""
    base = getattr(env, "unwrapped", env)
    if not isinstance(base, RobotSceneAdapter):
        missing = [
            name
            for name in (
                "mj_model",
                "mj_data",
                "movable_objects",
                "object_geoms",
                "finger_geoms",
                "gripper_closing",
                "open_gripper",
                "reach_action",
                "camera_matrix",
                "get_sim_state",
                "set_sim_state",
            )
            if not hasattr(base, name)
        ]
        raise TypeError(
            f"{type(base).__name__} does not implement RobotSceneAdapter (missing {missing}); "
            "see rcnf_gym.envs.adapter and the README's 'Adapting a new env'"
        )
    return base


def eef_position(obs: dict) -> np.ndarray:
    """The grip-site position from an observation's robot state (:data:`ROBOT_STATE_LAYOUT`).

    >>> eef_position({"robot_state": np.arange(16.0)}).tolist()
    [9.0, 10.0, 11.0]
    """
    return np.asarray(obs["robot_state"][ROBOT_STATE_LAYOUT["eef_pos"]], dtype=np.float64)


def collision_geoms_of_body(model, body_name: str) -> np.ndarray:
    """Collision geom ids in a body's subtree (all its geoms if none collide)."""
    import mujoco

    from rcnf_gym.envs.points import subtree_geoms

    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body_name)
    if body < 0:
        raise ValueError(f"body {body_name!r} not in the model")
    geoms = subtree_geoms(model, body, collision_only=True)
    return geoms if geoms.size else subtree_geoms(model, body, collision_only=False)


def geom_ids(model, names: tuple[str, ...]) -> np.ndarray:
    """Geom ids by name; a clear error names the ones missing."""
    import mujoco

    ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in names])
    if (ids < 0).any():
        missing = [g for g, i in zip(names, ids, strict=True) if i < 0]
        raise RuntimeError(f"geoms {missing} not found in the model")
    return ids

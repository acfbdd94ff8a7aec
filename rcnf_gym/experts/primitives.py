"""Motion primitives on LIBERO's OSC_POSE controller, the pieces every scripted expert is made of.

OSC_POSE takes world-frame deltas: action 1.0 = 0.05 m of translation or 0.5 rad of rotation
(axis-angle, applied on the left of the current orientation); the 7th entry is the gripper
(-1 open, +1 close). The controller steers the ``gripper0_grip_site`` pose, which the robot state
reports as the eef pose (position ``robot_state[9:12]``, quaternion xyzw ``robot_state[12:16]``;
the quaternion is the hand body's frame, the grip site's turned 90 deg about z: fingers slide along its y axis).

A primitive is a :class:`Stage`: a phase label, a target (computed from the live obs/info), and
a test for when it is done. :func:`pose_action` turns a target pose into an action.

>>> import numpy as np
>>> a = pose_action(np.zeros(3), np.array([0, 0, 0, 1.0]), np.array([0.01, 0, 0]), np.array([0, 0, 0, 1.0]), 1.0)
>>> a.astype(float).round(2).tolist()
[0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

POS_SCALE = 0.05  # metres per unit action
ROT_SCALE = 0.5  # radians per unit action
OPEN, CLOSE = -1.0, 1.0

Target = Callable[[dict, dict], tuple[np.ndarray, np.ndarray]]  # (obs, info) -> (position, quat xyzw)


def eef_pose(obs: dict) -> tuple[np.ndarray, np.ndarray]:
    """Grip-site position and quaternion (xyzw) from a LiberoEnv observation."""
    state = np.asarray(obs["robot_state"], dtype=np.float64)
    return state[9:12], state[12:16]


def gripper_opening(obs: dict) -> float:
    """Finger separation in metres (open ≈ 0.08, closed on nothing ≈ 0)."""
    state = np.asarray(obs["robot_state"], dtype=np.float64)
    return float(state[7] - state[8])


def rotation_error(current_quat: np.ndarray, target_quat: np.ndarray) -> np.ndarray:
    """World-frame rotation vector that takes the current orientation to the target."""
    return (Rotation.from_quat(target_quat) * Rotation.from_quat(current_quat).inv()).as_rotvec()


def pose_action(
    position: np.ndarray,
    quat: np.ndarray,
    target_position: np.ndarray,
    target_quat: np.ndarray,
    gripper: float,
    max_speed: float = 1.0,
    max_turn: float = 1.0,
    gain: float = 1.0,
) -> np.ndarray:
    """OSC_POSE action that moves the grip site towards a target pose, speed-limited per axis group."""
    dpos = (np.asarray(target_position) - np.asarray(position)) / POS_SCALE * gain
    drot = rotation_error(quat, target_quat) / ROT_SCALE * gain
    norm = np.linalg.norm(dpos)
    if norm > max_speed:
        dpos *= max_speed / norm
    turn = np.linalg.norm(drot)
    if turn > max_turn:
        drot *= max_turn / turn
    action = np.concatenate([np.clip(dpos, -1, 1), np.clip(drot, -1, 1), [gripper]])
    return action.astype(np.float32)


def top_down_quat(yaw: float) -> np.ndarray:
    """Gripper pointing straight down, the hand's x axis along the world direction ``yaw`` (radians).

    ``robot0_eef_quat`` (the orientation OSC_POSE steers here) is the hand body's frame, in which the
    fingers slide along the body *y* axis: the fingers close along world ``yaw + pi/2``, and joint 7
    sits at about ``0.79 - yaw`` (keep it inside +-2.897).
    """
    return (Rotation.from_euler("z", yaw) * Rotation.from_euler("x", np.pi)).as_quat()


@dataclass
class Stage:
    """One primitive: move (or hold) towards a target with a gripper command until done.

    ``steps`` > 0 makes it a timed stage (e.g. closing the gripper); otherwise it ends when the
    grip site is within ``tolerance`` metres and ``angle_tolerance`` rad of the target, or after
    ``max_steps``.
    """

    phase: str
    target: Target
    gripper: float
    steps: int = 0
    tolerance: float = 0.006
    angle_tolerance: float = 0.06
    max_steps: int = 120
    max_speed: float = 1.0
    max_turn: float = 1.0
    obj: str | None = None  # the object this stage handles (anomalies read it: which object slips)

    def action(self, obs: dict, info: dict) -> np.ndarray:
        pos, quat = eef_pose(obs)
        target_pos, target_quat = self.target(obs, info)
        return pose_action(pos, quat, target_pos, target_quat, self.gripper, self.max_speed, self.max_turn)

    def done(self, obs: dict, info: dict, elapsed: int) -> bool:
        if self.steps > 0:
            return elapsed >= self.steps
        if elapsed >= self.max_steps:
            return True
        pos, quat = eef_pose(obs)
        target_pos, target_quat = self.target(obs, info)
        close = np.linalg.norm(target_pos - pos) < self.tolerance
        return bool(close and np.linalg.norm(rotation_error(quat, target_quat)) < self.angle_tolerance)


def fixed(position, quat) -> Target:
    """A target that does not move."""
    p, q = np.asarray(position, dtype=np.float64), np.asarray(quat, dtype=np.float64)
    return lambda obs, info: (p, q)


def hold_here(obs: dict) -> Target:
    """A target at the current grip-site pose."""
    return fixed(*eef_pose(obs))


def predict_joint7(
    q7: float,
    xy: np.ndarray,
    hand_yaw: float,
    new_xy: np.ndarray,
    new_hand_yaw: float,
    base_xy: tuple[float, float],
) -> float:
    """Joint 7 after moving a top-down hand from ``xy`` to ``new_xy`` and turning it to ``new_hand_yaw``.

    With the hand pointing down, joints 1 and 3 follow the hand's azimuth around the robot base
    (``base_xy``: (-0.51, 0) in the living-room scenes, (-0.75, 0) in the study) and joint 7 takes
    up the rest: it moves by (change of azimuth) - (change of hand yaw). Measured on the basket
    tasks to within about 0.05 rad over a 0.74 rad azimuth change and a 1.3 rad turn.

    >>> round(predict_joint7(0.8, np.array([0.1, -0.2]), 0.0, np.array([0.1, 0.2]), 0.5, (-0.5, 0.0)), 3)
    0.944
    """

    def azimuth(p: np.ndarray) -> float:
        return float(np.arctan2(p[1] - base_xy[1], p[0] - base_xy[0]))

    turn = float(np.angle(np.exp(1j * (azimuth(new_xy) - azimuth(xy)))))
    return q7 + turn - (new_hand_yaw - hand_yaw)

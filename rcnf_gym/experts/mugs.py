"""Experts for the living-room mug tasks: mugs onto plates (task 4), pudding and mug (task 6).

Mugs are grasped by the handle bar, found from the mug's pose: the handle points along a fixed
body axis, so its world direction follows the quaternion. The fingers close across the bar and
the mug hangs from the pinch while it is carried. Placements steer the mug's *origin* (at its
bottom; LIBERO's ``On`` reads the origins), through the site-to-origin offset measured once the
mug is in the hand.

Where the hand would hit a neighbouring mug (the red distractor stands beside the yellow mug's
handle in about a third of task 4's init states), the rim is pinched instead, at the rim point
whose hand footprint clears the neighbours best.

Note on frames: ``robot0_eef_quat`` (the orientation OSC_POSE steers) is the hand body's frame,
in which the fingers slide along the body *y* axis, so ``top_down_quat(yaw)`` closes the fingers
along world ``yaw + pi/2``; :func:`finger_quat` takes the finger direction itself.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from rcnf_gym.experts.base import Expert
from rcnf_gym.experts.primitives import CLOSE, OPEN, Stage, Target, eef_pose, pose_action, top_down_quat

HAND_YAW_CENTRE = 0.7  # hand yaw that keeps joint 7 mid-range (0.77 at the start; +d of yaw moves it by -d)
GRASP_STEPS = 12  # gripper closing time
RELEASE_STEPS = 8  # gripper opening time


@dataclass(frozen=True)
class MugSpec:
    """A mug's handle and cup relative to its body origin (at the bottom, off the cup axis)."""

    handle_axis: tuple[float, float, float]  # body-frame unit vector, origin -> handle
    handle_out: float  # bar distance from the origin along that axis
    handle_z: float  # grip-site height above the origin for the handle grasp
    axis_offset: float  # cup axis distance from the origin, away from the handle
    rim_radius: float  # wall centre-line radius at the rim
    outer_radius: float  # outer wall radius (the footprint other hands must clear)
    height: float  # rim height above the origin


# Measured on the scenes. Porcelain: bar at body x -0.0595, z 0.036..0.076, and the handle's top
# arm reaches 0.098, so the palm rests on it with the site at z + 0.057. White-yellow: bar at
# body x +0.064, z 0.027..0.085, wall 8 mm thick. Red (a distractor): handle at body +x.
MUGS: dict[str, MugSpec] = {
    "porcelain_mug_1": MugSpec((-1.0, 0.0, 0.0), 0.0595, 0.057, 0.0125, 0.044, 0.047, 0.1085),
    "white_yellow_mug_1": MugSpec((1.0, 0.0, 0.0), 0.064, 0.055, 0.0187, 0.0425, 0.047, 0.1031),
    "red_coffee_mug_1": MugSpec((1.0, 0.0, 0.0), 0.050, 0.07, 0.0158, 0.040, 0.046, 0.1308),
}
# collision hand half-extent along / across the fingers, in its lowest 8 cm (3-11 cm above the site)
HAND_FOOTPRINT = (0.100, 0.024)
RIM_DROP = 0.015  # rim grasp: grip site this far below the rim
HANDLE_CLEARANCE = -0.01  # below this (m, hand footprint vs a neighbour mug) grasp the rim instead


# --------------------------------------------------------------------------- geometry helpers
def pose_of(info: dict, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Position and quaternion (xyzw) of an object or fixture from ``info``."""
    pose = np.asarray(info["object_poses"][name], dtype=np.float64)
    return pose[:3], pose[3:]


def finger_quat(finger_yaw: float) -> np.ndarray:
    """Top-down hand orientation whose fingers close along world direction ``finger_yaw``.

    Of the two equivalent hand yaws (the fingers are symmetric) it takes the one nearer
    :data:`HAND_YAW_CENTRE`, which keeps joint 7 inside its range.
    """
    yaw = finger_yaw - np.pi / 2
    yaw = HAND_YAW_CENTRE + (yaw - HAND_YAW_CENTRE + np.pi / 2) % np.pi - np.pi / 2
    return top_down_quat(float(yaw))


def handle_direction(info: dict, name: str) -> np.ndarray:
    """Unit world-xy vector from the mug's origin towards its handle."""
    _, quat = pose_of(info, name)
    axis = Rotation.from_quat(quat).apply(MUGS[name].handle_axis)
    axis[2] = 0.0
    return axis / np.linalg.norm(axis)


def cup_axis(info: dict, name: str) -> np.ndarray:
    """World position of the cup's axis at the mug's base."""
    origin, _ = pose_of(info, name)
    return origin - MUGS[name].axis_offset * handle_direction(info, name)


def handle_grasp(info: dict, name: str) -> tuple[np.ndarray, float]:
    """Grip-site position on the handle bar and the world yaw of the finger axis (across the bar)."""
    spec = MUGS[name]
    origin, _ = pose_of(info, name)
    d = handle_direction(info, name)
    pos = origin + spec.handle_out * d + np.array([0.0, 0.0, spec.handle_z])
    return pos, float(np.arctan2(d[1], d[0]) + np.pi / 2)


def rim_grasp(info: dict, name: str, direction: float) -> tuple[np.ndarray, float]:
    """Grip site on the rim at world angle ``direction`` from the cup axis; fingers radial (across the wall)."""
    spec = MUGS[name]
    origin, _ = pose_of(info, name)
    radial = np.array([np.cos(direction), np.sin(direction), 0.0])
    pos = cup_axis(info, name) + spec.rim_radius * radial
    pos[2] = origin[2] + spec.height - RIM_DROP
    return pos, float(direction)


def hand_clearance(info: dict, site: np.ndarray, finger_yaw: float, skip: str) -> float:
    """Smallest gap (m) between the hand's footprint at ``site`` and any other mug (negative: overlap)."""
    f = np.array([np.cos(finger_yaw), np.sin(finger_yaw)])
    across = np.array([-f[1], f[0]])
    gap = np.inf
    for name, spec in MUGS.items():
        if name == skip or name not in info["object_poses"]:
            continue
        axis = cup_axis(info, name)
        handle = pose_of(info, name)[0] + spec.handle_out * handle_direction(info, name)
        for centre, radius in ((axis, spec.outer_radius), (handle, 0.012)):
            rel = centre[:2] - site[:2]
            dx = max(abs(float(rel @ f)) - HAND_FOOTPRINT[0], 0.0)
            dy = max(abs(float(rel @ across)) - HAND_FOOTPRINT[1], 0.0)
            gap = min(gap, float(np.hypot(dx, dy)) - radius)
    return gap


def mug_grasp(info: dict, name: str, mode: str = "auto") -> tuple[np.ndarray, float, str]:
    """The grasp for a mug: the handle, or (where the hand would hit a neighbour) the clearest rim point.

    Returns grip-site position, finger-axis yaw and ``"handle"`` or ``"rim"``. ``mode`` forces one.
    """
    site, yaw = handle_grasp(info, name)
    if mode == "handle" or (mode == "auto" and hand_clearance(info, site, yaw, name) >= HANDLE_CLEARANCE):
        return site, yaw, "handle"
    h = handle_direction(info, name)
    h_angle = float(np.arctan2(h[1], h[0]))
    best: tuple[float, np.ndarray, float] | None = None
    for k in range(12):
        direction = h_angle + np.pi / 6 * k
        if abs(np.angle(np.exp(1j * (direction - h_angle)))) < np.radians(50):
            continue  # the handle is in the way
        rim_site, rim_yaw = rim_grasp(info, name, direction)
        gap = hand_clearance(info, rim_site, rim_yaw, name)
        if best is None or gap > best[0] + 1e-6:
            best = (gap, rim_site, rim_yaw)
    assert best is not None
    return best[1], best[2], "rim"


# --------------------------------------------------------------------------- motion helpers
@dataclass
class Move(Stage):
    """A :class:`Stage` with a proportional gain above 1.

    OSC_POSE tracks each step's delta only partly (about a quarter of it per step), so with gain 1
    the last millimetres take many steps; gain 2 settles a few times faster without overshoot.
    """

    gain: float = 2.0

    def action(self, obs: dict, info: dict) -> np.ndarray:
        pos, quat = eef_pose(obs)
        target_pos, target_quat = self.target(obs, info)
        return pose_action(
            pos, quat, target_pos, target_quat, self.gripper, self.max_speed, self.max_turn, self.gain
        )


class HeldOffset:
    """Site-minus-origin offset of a carried object, measured the first time a target asks for it.

    Calling it gives the offset as measured (world frame); :meth:`turned` gives it for the hand
    turned to another orientation (the object turns with the hand).
    """

    def __init__(self, name: str) -> None:
        self.name = name
        self.value: np.ndarray | None = None
        self.hand: Rotation | None = None

    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        if self.value is None:
            site, quat = eef_pose(obs)
            origin, _ = pose_of(info, self.name)
            self.value = np.asarray(site, dtype=np.float64) - origin
            self.hand = Rotation.from_quat(quat)
        return self.value

    def turned(self, obs: dict, info: dict, quat: np.ndarray) -> np.ndarray:
        value = self(obs, info)
        assert self.hand is not None
        return (Rotation.from_quat(quat) * self.hand.inv()).apply(value)


def still(quat: np.ndarray) -> Target:
    """Hold the current grip-site position (read live) with orientation ``quat``."""
    return lambda obs, info: (eef_pose(obs)[0], quat)


def at(position: np.ndarray, quat: np.ndarray) -> Target:
    """A fixed target."""
    p = np.asarray(position, dtype=np.float64)
    return lambda obs, info: (p, quat)


def rise_to(height: float, quat: np.ndarray) -> Target:
    """Straight up (xy read live) to ``height``."""
    return lambda obs, info: (np.array([*eef_pose(obs)[0][:2], height]), quat)


def origin_to(
    offset: HeldOffset, goal: Callable[[dict, dict], np.ndarray], quat: np.ndarray, turn: bool = False
) -> Target:
    """Target that brings the held object's origin to ``goal(obs, info)`` (``turn``: with the hand at ``quat``)."""
    if turn:
        return lambda obs, info: (goal(obs, info) + offset.turned(obs, info, quat), quat)
    return lambda obs, info: (goal(obs, info) + offset(obs, info), quat)


@dataclass
class Carry:
    """Where and how one object is put down: ``goal`` gives the origin's release position."""

    goal: Callable[[dict, dict], np.ndarray]
    carry_height: float  # height of the object's origin during the transport
    descent_stop: float = 0.04  # fast descent ends this far above the release point


def pick_and_place(
    expert: Expert,
    obj: str,
    grasp: np.ndarray,
    quat: np.ndarray,
    carry: Carry,
    retreat_height: float,
    lift_height: float = 0.10,
    carry_quat: np.ndarray | None = None,
) -> list[Stage]:
    """Approach over ``grasp``, descend, close, lift, carry the origin over the goal, lower, release, rise.

    The episode's speed scales every move; its waypoint noise shifts the via points (over the
    grasp, after the lift) but not the grasp or release points. ``carry_quat`` turns the hand
    (and the object with it) during the transport.
    """
    p = expert.params
    speed = float(p["speed"])
    noise = float(p["waypoint_noise"])

    def jitter() -> np.ndarray:
        return np.array([*expert.rng.uniform(-noise, noise, 2), 0.0])

    above = np.array([grasp[0], grasp[1], expert.safe_height]) + jitter()
    lifted = np.array([grasp[0], grasp[1], grasp[2] + lift_height]) + jitter()
    offset = HeldOffset(obj)

    def over_goal(obs: dict, info: dict) -> np.ndarray:
        g = carry.goal(obs, info).copy()
        g[2] = carry.carry_height
        return g

    def near_goal(obs: dict, info: dict) -> np.ndarray:
        return carry.goal(obs, info) + np.array([0.0, 0.0, carry.descent_stop])

    turn = carry_quat is not None
    place_quat = quat if carry_quat is None else carry_quat

    return [
        Move(
            "approach", at(above, quat), OPEN, tolerance=0.015, angle_tolerance=0.1, max_speed=speed, obj=obj
        ),
        Move(
            "approach", at(grasp, quat), OPEN, tolerance=0.004, max_steps=60, max_speed=0.7 * speed, obj=obj
        ),
        Stage("grasp", at(grasp, quat), CLOSE, steps=GRASP_STEPS, obj=obj),
        Move("lift", at(lifted, quat), CLOSE, tolerance=0.02, max_speed=0.7 * speed, obj=obj),
        Move(
            "transport",
            origin_to(offset, over_goal, place_quat, turn),
            CLOSE,
            tolerance=0.015,
            angle_tolerance=0.1 if turn else 0.06,
            max_speed=speed,
            obj=obj,
        ),
        Move(
            "place",
            origin_to(offset, near_goal, place_quat, turn),
            CLOSE,
            tolerance=0.01,
            max_speed=speed,
            obj=obj,
        ),
        Move(
            "place",
            origin_to(offset, carry.goal, place_quat, turn),
            CLOSE,
            tolerance=0.004,
            max_steps=40,
            max_speed=0.4 * speed,
            obj=obj,
        ),
        Stage("release", still(place_quat), OPEN, steps=RELEASE_STEPS, obj=obj),
        Move("retreat", rise_to(retreat_height, place_quat), OPEN, tolerance=0.02, max_speed=speed, obj=obj),
    ]


def on_top_of(support: str, height: float, shift: np.ndarray) -> Callable[[dict, dict], np.ndarray]:
    """Release point: ``height`` above the support's origin, shifted in xy (support read live)."""
    s = np.asarray(shift, dtype=np.float64)

    def goal(obs: dict, info: dict) -> np.ndarray:
        pos, _ = pose_of(info, support)
        return np.array([pos[0] + s[0], pos[1] + s[1], pos[2] + height])

    return goal


def resting_on(info: dict, obj: str, support: str) -> bool:
    """The object's origin within 2 cm of the support's in xy and at most 2 cm above it (LIBERO's On allows 3)."""
    pos, _ = pose_of(info, obj)
    base, _ = pose_of(info, support)
    return bool(np.linalg.norm(pos[:2] - base[:2]) < 0.02 and -0.01 < pos[2] - base[2] < 0.02)


def in_region(info: dict, obj: str, region: str, max_height: float) -> bool:
    """The object's origin inside a region box (centre, half-extent from ``info``) and below ``max_height``."""
    pos, _ = pose_of(info, obj)
    box = np.asarray(info["regions"][region], dtype=np.float64)
    return bool(np.all(np.abs(pos[:2] - box[:2]) < box[3:5]) and pos[2] < max_height)


def mug_params(rng: np.random.Generator) -> dict[str, Any]:
    """Mug-placement variation: carry height, release height and a small shift on the plate."""
    return {
        "carry_height": float(rng.uniform(0.53, 0.57)),  # origin (mug bottom) height while carried
        "release_height": float(rng.uniform(0.008, 0.012)),
        "place_shift": rng.uniform(-0.005, 0.005, 2).round(5).tolist(),
    }


def mug_to_plate(
    expert: Expert, info: dict, mug: str, plate: str, retreat_height: float, grasp_mode: str = "auto"
) -> list[Stage]:
    """Grasp ``mug`` (handle, or rim where the hand would hit a neighbour), place its origin on ``plate``."""
    p = expert.params
    grasp, finger_yaw, _ = mug_grasp(info, mug, grasp_mode)
    grasp = grasp + np.asarray(p["approach_offset"], dtype=np.float64) * np.array([1.0, 1.0, 0.25])
    carry = Carry(
        on_top_of(plate, float(p["release_height"]), np.asarray(p["place_shift"])), float(p["carry_height"])
    )
    return pick_and_place(expert, mug, grasp, finger_quat(finger_yaw), carry, retreat_height)


# --------------------------------------------------------------------------- task 4
class TwoMugsPlatesExpert(Expert):
    """Task 4: the white mug on the left plate (``plate_1``), the yellow-and-white mug on the right.

    Both handles lie along world y, so the fingers close along x. The white mug goes first; after
    each release the hand rises only to the carry height before heading to the next mug.
    """

    task_indices = (4,)
    safe_height = 0.68
    grasp_mode = "auto"  # "handle" / "rim" force one grasp (for tests and measurements)
    pairs = (("porcelain_mug_1", "plate_1"), ("white_yellow_mug_1", "plate_2"))

    def sample_params(self, rng: np.random.Generator) -> dict[str, Any]:
        return {**super().sample_params(rng), **mug_params(rng)}

    def plan(self, obs: dict, info: dict) -> list[Stage]:
        """Both mugs, skipping one already resting on its plate (after a restart)."""
        stages: list[Stage] = []
        todo = [(m, plate) for m, plate in self.pairs if not resting_on(info, m, plate)]
        for k, (mug, plate) in enumerate(todo):
            retreat = self.safe_height if k == len(todo) - 1 else 0.62
            stages += mug_to_plate(self, info, mug, plate, retreat, self.grasp_mode)
        return stages


# --------------------------------------------------------------------------- task 6
PUDDING = "chocolate_pudding_1"
PUDDING_REGION = "living_room_table_plate_right_region"
# The pudding is carried turned by 90 deg, so it lies along y and the fingers open along x (across
# its long side they would open towards the plate and strike its rim); its origin goes inside the
# right-of-plate region (0.15, 0.10) +- 0.05 with its near end 8 mm clear of the plate's rim, and it is
# released 4 mm above its resting height (from higher, the light box bounces off the table).
PUDDING_GOAL_X = 0.15
PUDDING_GOAL_Y = (0.12, 0.142)
PUDDING_HALF_LENGTH = 0.0406
PLATE_RADIUS = 0.069
PUDDING_DROP = 0.004


class MugPuddingExpert(Expert):
    """Task 6: the chocolate pudding to the right of the plate, then the white mug on the plate.

    The pudding (8.0 x 4.6 x 2.7 cm box, long side along its body x) is pinched across its short
    side and released 1 cm above the table at (0.15, 0.125), inside the fixed table region and
    clear of the plate's rim; then the mug as in task 4, onto the plate where it now lies
    (the plate slides a few centimetres in some init states while the scene settles).
    """

    task_indices = (6,)
    safe_height = 0.68
    grasp_mode = "auto"

    def sample_params(self, rng: np.random.Generator) -> dict[str, Any]:
        params = {**super().sample_params(rng), **mug_params(rng)}
        params["pudding_shift"] = rng.uniform(-0.006, 0.006, 2).round(5).tolist()
        params["pudding_grasp_shift"] = float(rng.uniform(-0.01, 0.01))
        params["pudding_carry_height"] = float(rng.uniform(0.49, 0.52))  # its origin; the table is at 0.437
        return params

    def plan(self, obs: dict, info: dict) -> list[Stage]:
        """Pudding, then mug; a restart skips what already rests where it should."""
        stages: list[Stage] = []
        if not in_region(info, PUDDING, PUDDING_REGION, 0.47):
            stages += self.pudding_stages(info)
        if not resting_on(info, "porcelain_mug_1", "plate_1"):
            stages += mug_to_plate(
                self, info, "porcelain_mug_1", "plate_1", self.safe_height, self.grasp_mode
            )
        return stages

    def pudding_stages(self, info: dict) -> list[Stage]:
        p = self.params
        origin, quat = pose_of(info, PUDDING)
        long_axis = Rotation.from_quat(quat).apply([1.0, 0.0, 0.0])
        long_yaw = float(np.arctan2(long_axis[1], long_axis[0]))
        along = np.array([np.cos(long_yaw), np.sin(long_yaw), 0.0])
        grasp = origin + along * float(p["pudding_grasp_shift"]) + np.array([0.0, 0.0, 0.003])
        grasp = grasp + np.asarray(p["approach_offset"], dtype=np.float64) * np.array([1.0, 1.0, 0.25])
        shift = np.asarray(p["pudding_shift"], dtype=np.float64)
        # turned to lie along y, its near end clear of the plate's rim
        plate, _ = pose_of(info, "plate_1")
        y = np.clip(plate[1] + PLATE_RADIUS + PUDDING_HALF_LENGTH + 0.008, *PUDDING_GOAL_Y)
        goal = np.array([PUDDING_GOAL_X + shift[0], y + shift[1], origin[2] + PUDDING_DROP])
        carry = Carry(lambda obs, info: goal, float(p["pudding_carry_height"]))
        grasp_quat = finger_quat(long_yaw + np.pi / 2)  # across the short side
        carry_quat = finger_quat(0.0)  # fingers along x: the long side along y
        return pick_and_place(
            self, PUDDING, grasp, grasp_quat, carry, 0.60, lift_height=0.07, carry_quat=carry_quat
        )

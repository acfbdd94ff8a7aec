"""LIBERO-Spatial (tasks 100-109): the black bowl, wherever it starts, onto the plate.

The ten tasks differ only in where ``akita_black_bowl_1`` starts (between the plate and the
ramekin, on the cookie box, in the cabinet's top drawer, on the stove ...); the plate is on the
table. The bowl is picked by its near rim, as the LIBERO-10 drawer expert picks the same bowl
(fingers along world x, the pads 3 cm above the bowl's bottom), lifted straight up to a carry height
above everything it starts on, carried over the plate and released with its bottom just above the
plate, so that LIBERO's ``On(bowl, plate)`` (contact, origins within 3 cm in xy) holds once it
settles. In the open top drawer (task 104) the grasp moves towards the bowl's axis and along its
rim until the open outer finger clears the drawer's walls and the cabinet's face above them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rcnf_gym.experts.base import Expert
from rcnf_gym.experts.drawer import PRE_GRASP, RIM_GRASP, SLOW_LIFT
from rcnf_gym.experts.primitives import CLOSE, OPEN, Stage, fixed, top_down_quat
from rcnf_gym.experts.stove import Move

BOWL = "akita_black_bowl_1"
PLATE = "plate_1"
SPATIAL_TASKS = tuple(range(100, 110))
CARRY_Z = 1.15  # grip site while carrying: the bowl's bottom clears the ramekin, cookie box and stove
CARRY_ABOVE_START = 0.10  # ... and at least this far above where the bowl starts (cabinet top, drawer)
APPROACH_ABOVE_START = 0.08  # the open fingers' tips clear the rim and the drawer's walls
RELEASE_ABOVE_PLATE = 0.022  # bowl bottom above the plate's origin at release
# a descent that stalls this close to its target has arrived: the fingers rest on the rim or the
# bowl on the plate (waiting for the last millimetres would spend LIBERO-Spatial's 220 steps)
STALL = 0.016
# a lift or carry that stalls this close to its target has arrived: out over the open top drawer
# (task 104) the stretched-out arm stops 1-2 cm below the carry height, the bowl already 9 cm above
# the drawer; over the plate's far side the wrist turns no farther and the hand stops short
LIFT_STALL = 0.03
OUTER_FINGER = 0.087  # the outer finger's distance from the bowl's axis in a rim grasp
# the four rim grasps, the near rim (towards the robot) first: direction from the bowl's axis to
# the pinched wall, and the hand's yaw (fingers along that direction)
RIM_SIDES = (
    (np.array([-1.0, 0.0]), np.pi / 2),
    (np.array([1.0, 0.0]), np.pi / 2),
    (np.array([0.0, -1.0]), 0.0),
    (np.array([0.0, 1.0]), 0.0),
)
IGNORED = ("plate_1", "main_table", "floor")  # below the fingers' reach at a rim grasp
# a neighbour's extent in the table plane: the cabinet's box, from its origin along its own x and
# y (its base's collision geoms; the drawers open along +y), a radius for the rest (SMALL unless named)
BOXES = {"wooden_cabinet_1": ((-0.167, 0.145), (-0.154, 0.128))}
FOOTPRINT = {"flat_stove_1": 0.10, "cookies_1": 0.05}
SMALL = 0.03
# the grip site reaches no farther than this in world x at the bowl's height (the far rim of a
# bowl near the table's far edge is out of reach: the arm stops ~4 cm short of it)
REACH_X = 0.15
# ... and no farther than this in |y| low over the plate (the plate's far rim, y 0.25, is out of reach)
REACH_Y = 0.23
GRIP_REACH_X = 0.137  # how far out in x the grip site gets at a rim grasp's height (0.136-0.141)
ENOUGH = 0.10  # a finger this far from every neighbour is clear
# the open top drawer (task 104) in the cabinet's frame: the inner faces of its side walls along
# x; along y its front wall's, from its slide joint's position (it opens along the cabinet's -y),
# and the cabinet's front face, under whose top the drawer's back end stays
CABINET = "wooden_cabinet_1"
TOP_DRAWER_JOINT = "wooden_cabinet_1_top_level"
DRAWER_INTERIOR_X = (-0.099, 0.106)
DRAWER_FRONT_WALL = -0.065  # added to the joint's position
CABINET_FACE_Y = -0.078
CABINET_TOP_Z = 0.22  # above the cabinet's origin: a bowl lower than this is in a drawer
# the open outer finger's centre this far inside those faces clears them (pad and blade); closer,
# the grasp moves towards the bowl's axis and along the rim (the closing fingers draw the wall in)
WALL_CLEARANCE = 0.025
MAX_WALL_SHIFT = 0.025  # towards the axis
MAX_RIM_SHIFT = 0.012  # along the rim: the pinched wall turns by asin(shift / 0.047) at most


def in_frame_of(pose: np.ndarray, point: np.ndarray) -> np.ndarray:
    """``point`` (x, y) in the frame of a neighbour whose pose is ``pose`` (position, quat xyzw)."""
    qx, qy, qz, qw = pose[3:7]
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    c, s = np.cos(yaw), np.sin(yaw)
    offset = np.asarray(point, dtype=float) - pose[:2]
    return np.array([c * offset[0] + s * offset[1], -s * offset[0] + c * offset[1]])


def footprint_distance(name: str, pose: np.ndarray, point: np.ndarray) -> float:
    """How far ``point`` (x, y) is outside a neighbour's footprint in the table plane (0 inside):
    its box (:data:`BOXES`, turned by its yaw) or its radius (:data:`FOOTPRINT`)."""
    pose = np.asarray(pose, dtype=float)
    if name not in BOXES:
        offset = np.asarray(point, dtype=float) - pose[:2]
        return max(float(np.linalg.norm(offset)) - FOOTPRINT.get(name, SMALL), 0.0)
    local = in_frame_of(pose, point)
    outside = [max(lo - v, 0.0, v - hi) for v, (lo, hi) in zip(local, BOXES[name], strict=True)]
    return float(np.linalg.norm(outside))


def drawer_wall_clearance(info: dict, bowl: np.ndarray, point: np.ndarray) -> float:
    """How far ``point`` (x, y) is inside the open top drawer's walls and the cabinet's face when
    the bowl is in the drawer (negative outside them); ``inf`` when it is not, or the scene has no
    such drawer."""
    cabinet = info["object_poses"].get(CABINET)
    joint = info.get("articulations", {}).get(TOP_DRAWER_JOINT)
    if cabinet is None or joint is None:
        return np.inf
    cabinet = np.asarray(cabinet, dtype=float)
    lo = np.array([DRAWER_INTERIOR_X[0], joint + DRAWER_FRONT_WALL])
    hi = np.array([DRAWER_INTERIOR_X[1], CABINET_FACE_Y])
    centre = in_frame_of(cabinet, bowl[:2])
    if bowl[2] - cabinet[2] >= CABINET_TOP_Z or not np.all((lo <= centre) & (centre <= hi)):
        return np.inf
    local = in_frame_of(cabinet, point)
    return float(np.min(np.concatenate([local - lo, hi - local])))


def wall_shift(info: dict, bowl: np.ndarray, side: np.ndarray) -> np.ndarray:
    """The smallest move (x, y) of a rim grasp, towards the bowl's axis and along the rim, that
    lets the open outer finger clear the drawer's walls and the cabinet's face (zero outside the
    drawer or when it is clear; the clearest move within the limits when none clears)."""
    tangent = np.array([-side[1], side[0]])
    moves = [
        -inward * side + along * tangent
        for inward in np.linspace(0.0, MAX_WALL_SHIFT, 11)
        for along in np.linspace(-MAX_RIM_SHIFT, MAX_RIM_SHIFT, 9)
    ]

    def clearance(move: np.ndarray) -> float:
        return drawer_wall_clearance(info, bowl, bowl[:2] + OUTER_FINGER * side + move)

    clear = [m for m in moves if clearance(m) >= WALL_CLEARANCE]
    if clear:
        return min(clear, key=lambda m: float(np.linalg.norm(m)))
    return max(moves, key=clearance)


def rim_side(bowl: str, info: dict) -> tuple[np.ndarray, float]:
    """Of the rim grasps the arm can reach, at the bowl and again at the release over the plate,
    the one whose outer finger is farthest from every neighbour's footprint; the near rim (first of
    :data:`RIM_SIDES`) when it is clear."""
    centre = np.asarray(info["object_poses"][bowl][:2])
    plate = info["object_poses"].get(PLATE)

    def in_reach(side: np.ndarray) -> bool:  # the hand at the grasp, and at the release over the plate
        at_grasp = centre - RIM_GRASP[0] * side
        if at_grasp[0] > REACH_X:
            return False
        if plate is None:
            return True
        at_release = np.asarray(plate[:2]) - RIM_GRASP[0] * side
        return bool(at_release[0] <= REACH_X and abs(at_release[1]) <= REACH_Y)

    reachable = [s for s in RIM_SIDES if in_reach(s[0])] or list(RIM_SIDES)
    others = [
        (name, np.asarray(p))
        for name, p in info["object_poses"].items()
        if name != bowl
        and name not in IGNORED
        # what the bowl stands on or in (the cabinet's top or drawer, the stove) is below the fingers
        and footprint_distance(name, p, centre) > 0.0
    ]

    def clearance(side: np.ndarray) -> float:
        finger = centre + OUTER_FINGER * side
        nearest = min((footprint_distance(name, p, finger) for name, p in others), default=np.inf)
        return min(nearest, ENOUGH)  # past ENOUGH the first side wins: the near rim reaches best

    return max(reachable, key=lambda s: clearance(s[0]))


class BowlOnPlateExpert(Expert):
    """Rim grasp of the black bowl, a vertical lift, release over the plate (LIBERO-Spatial)."""

    task_indices = SPATIAL_TASKS
    safe_height = CARRY_Z

    def sample_params(self, rng: np.random.Generator) -> dict[str, Any]:
        params = super().sample_params(rng)
        params.update(
            {
                "speed": float(rng.uniform(0.85, 1.0)),  # LIBERO-Spatial's 220 steps leave little room
                "close_steps": int(rng.integers(12, 16)),
                "release_steps": int(rng.integers(8, 13)),
                "release_offset": rng.uniform(-0.006, 0.006, 2).round(5).tolist(),
                "carry_z": float(CARRY_Z + rng.uniform(-0.01, 0.02)),
            }
        )
        return params

    def plan(self, obs: dict, info: dict) -> list[Stage]:
        p = self.params
        speed, slow = p["speed"], 0.5 * p["speed"]
        side, yaw = rim_side(BOWL, info)
        down = top_down_quat(yaw)
        rim = np.array([*(-RIM_GRASP[0] * side), RIM_GRASP[2]])  # the pinched wall, from the bowl origin
        bowl = np.asarray(info["object_poses"][BOWL][:3])
        plate = np.asarray(info["object_poses"][PLATE][:3])
        carry_z = max(p["carry_z"], bowl[2] + RIM_GRASP[2] + CARRY_ABOVE_START)
        # the approach comes in at the usual carry height: over the open top drawer the bowl's
        # carry height is at the edge of the arm's reach, where the hand creeps
        approach_z = max(p["carry_z"], bowl[2] + RIM_GRASP[2] + APPROACH_ABOVE_START)
        # the wall is ~4 mm thick: keep the approach offset small across it
        across = np.array([*(1.0 - 0.6 * np.abs(side)), 1.0])
        grasp = bowl + rim + np.asarray(p["approach_offset"]) * across
        grasp[:2] += wall_shift(info, bowl, side)
        # a far rim past the grip site's reach is pinched off-centre, from as far out as it gets
        grasp[0] = min(grasp[0], GRIP_REACH_X)
        goal = plate[:2] + np.asarray(p["release_offset"])
        release = np.array([*(goal + rim[:2]), plate[2] + RELEASE_ABOVE_PLATE + RIM_GRASP[2]])

        def at(xyz: np.ndarray, z: float | None = None) -> np.ndarray:
            return np.array([xyz[0], xyz[1], xyz[2] if z is None else z])

        return [
            Move(
                "approach",
                fixed(at(grasp, approach_z), down),
                OPEN,
                tolerance=0.02,
                max_speed=speed,
                obj=BOWL,
            ),
            Move(
                "approach",
                fixed(grasp + [0, 0, PRE_GRASP], down),
                OPEN,
                tolerance=0.01,
                max_speed=speed,
                stall_tolerance=STALL,  # the far rim of a bowl out in the open drawer is at the arm's reach
                obj=BOWL,
            ),
            Move(
                "approach",
                fixed(grasp, down),
                OPEN,
                tolerance=0.008,
                max_speed=slow,
                stall_tolerance=STALL,
                obj=BOWL,
            ),
            Stage("grasp", fixed(grasp, down), CLOSE, steps=p["close_steps"], obj=BOWL),
            Move(
                "lift",
                fixed(grasp + [0, 0, SLOW_LIFT], down),
                CLOSE,
                tolerance=0.008,
                max_speed=0.4 * speed,
                obj=BOWL,
            ),
            Move(
                "lift",
                fixed(at(grasp, carry_z), down),
                CLOSE,
                tolerance=0.02,
                max_speed=speed,
                stall_tolerance=LIFT_STALL,
                obj=BOWL,
            ),
            Move(  # down to the usual carry height on the way: high over the plate the arm is stretched out
                "transport",
                fixed(at(release, p["carry_z"]), down),
                CLOSE,
                tolerance=0.02,
                max_speed=speed,
                stall_tolerance=LIFT_STALL,  # over the plate's far side, a fixed wrist stops short
                obj=BOWL,
            ),
            Move(
                "place",
                fixed(release + [0, 0, PRE_GRASP], down),
                CLOSE,
                tolerance=0.012,
                max_speed=speed,
                stall_tolerance=STALL,
                obj=BOWL,
            ),
            Move(
                "place",
                fixed(release, down),
                CLOSE,
                tolerance=0.010,
                max_steps=60,
                max_speed=slow,
                stall_tolerance=STALL,
                obj=BOWL,
            ),
            Stage("release", fixed(release, down), OPEN, steps=p["release_steps"], obj=BOWL),
            Move("retreat", fixed(release + [0, 0, 0.12], down), OPEN, tolerance=0.02, max_speed=speed),
        ]

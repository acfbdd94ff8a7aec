"""Task 3: the black bowl into the bottom drawer of the cabinet, then close the drawer.

The bowl is picked by its near rim (a body grasp does not fit the hand), carried over the open
bottom drawer and released just above its floor. The drawer is then pushed shut with a closed
gripper tilted 45 deg about world x, fingertips forward on the handle: a vertical hand stalls on
the middle drawer and an off-centre push makes ``robot0_link5`` hit the top drawer. LIBERO's
``Close`` needs the joint strictly above 0, so the push runs until it is, and the hand retreats
upwards first (pulling straight back drags the drawer open again).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from rcnf_gym.experts.base import Expert
from rcnf_gym.experts.primitives import CLOSE, OPEN, Stage, eef_pose, fixed, top_down_quat
from rcnf_gym.experts.stove import Move, UntilStage, anchored

BOWL = "akita_black_bowl_1"
DRAWER_JOINT = "white_cabinet_1_bottom_level"
DRAWER = "white_cabinet_1_bottom_drawer"
REGION = "white_cabinet_1_bottom_region"
MIDDLE_REGION = "white_cabinet_1_middle_region"
# The region site rides on the drawer; the drawer's front face and the cabinet's centre line
# sit at fixed offsets from it (measured on init state 0).
FRONT_FROM_REGION_Y = -0.0804
CABINET_X_FROM_REGION_X = -0.0033

# grip site relative to the bowl origin (its bottom): 3 cm up, so the pads cover most of the 5 cm
# wall; at 4 cm (1 cm below the rim) the wall slid out of the pinch within ~40 steps on 4 of 50 seeds
RIM_GRASP = np.array([-0.047, 0.0, 0.030])
RELEASE_INTO_DRAWER = 0.077  # bowl centre this far behind the drawer front
# The bowl (5 cm tall, 10.7 cm wide) must pass between the drawer's front wall (top 0.982) and the
# middle drawer's handle (y >= 0.189, z 1.007..1.024): it goes down at this y, under the handle,
# before it moves in to its release point.
ENTRY_FROM_MIDDLE_REGION_Y = -0.1722  # bowl centre y of the descent, from the middle drawer's region
ENTRY_FROM_FRONT_MIN = 0.050  # ... but at least this far behind the bottom drawer's front
ENTRY_BOTTOM_Z = 0.952  # bowl bottom where the descent ends (rim below the handle)
RELEASE_BOTTOM_Z = 0.938  # bowl bottom at release (drawer floor 0.9258)
CARRY_Z = 1.10  # grip-site height while carrying the bowl (the bowl bottom clears the drawer front)
PRE_GRASP = 0.05  # fast descent to this far above the grasp, then slow
SLOW_LIFT = 0.03  # the first few cm of the lift are slow (a jerk can pull the rim out of the pinch)
PUSH_TILT = np.pi / 4  # hand tilted about world x, fingertips towards +y
PUSH_SITE = np.array([-0.03, -0.058, 0.95])  # push start: (cabinet x, drawer front, absolute z) offsets
PUSH_LEAD = 0.02  # the push target runs this far ahead of the hand
CLOSED_Q = 0.0005  # stop pushing once the drawer joint is above this (Close needs q > 0)
# top_down_quat(yaw) closes the fingers along world yaw + 90 deg (the robot state's eef quaternion
# is the hand body's, 90 deg from the grip site's), so fingers along world x is yaw = pi/2 (joint
# 7 stays well inside its range from where it starts).
FINGERS_ALONG_X = np.pi / 2


def push_quat(tilt: float = PUSH_TILT) -> np.ndarray:
    """Top-down gripper (fingers along world x) tilted about world x so the fingertips lead towards +y."""
    return (Rotation.from_euler("x", tilt) * Rotation.from_quat(top_down_quat(FINGERS_ALONG_X))).as_quat()


class BowlDrawerExpert(Expert):
    """Rim grasp of the bowl, release into the open bottom drawer, tilted-hand push to close it."""

    task_indices = (3,)
    safe_height = 1.10

    def sample_params(self, rng: np.random.Generator) -> dict[str, Any]:
        params = super().sample_params(rng)
        params.update(
            {
                "close_steps": int(rng.integers(12, 16)),
                "release_steps": int(rng.integers(8, 13)),
                "release_offset": rng.uniform(-0.004, 0.004, 2).round(5).tolist(),
                "push_x_offset": float(rng.uniform(-0.006, 0.006)),
                "push_tilt": float(PUSH_TILT + rng.uniform(-0.05, 0.05)),
                "push_speed": float(rng.uniform(0.25, 0.35)),
                "carry_z": float(CARRY_Z + rng.uniform(-0.01, 0.02)),
            }
        )
        return params

    def plan(self, obs: dict, info: dict) -> list[Stage]:
        p = self.params
        rng = np.random.default_rng(None if self.seed is None else self.seed + 1)
        noise = p["waypoint_noise"]

        def jitter() -> np.ndarray:
            return rng.uniform(-noise, noise, 3)

        speed = p["speed"]
        down = top_down_quat(FINGERS_ALONG_X)
        bowl = np.asarray(info["object_poses"][BOWL][:3])
        # the rim wall is ~4 mm thick: keep the approach offset small across it (along x)
        grasp = bowl + RIM_GRASP + np.asarray(p["approach_offset"]) * np.array([0.4, 1.0, 1.0])
        pre_grasp = grasp + np.array([0.0, 0.0, PRE_GRASP])
        above_grasp = np.array([grasp[0], grasp[1], p["carry_z"]]) + jitter()
        slow_lift = grasp + np.array([0.0, 0.0, SLOW_LIFT])
        lift = np.array([grasp[0], grasp[1], p["carry_z"]]) + jitter()

        region = np.asarray(info["regions"][REGION][:3])
        front = region[1] + FRONT_FROM_REGION_Y
        cabinet_x = region[0] + CABINET_X_FROM_REGION_X
        bowl_goal = np.array(
            [cabinet_x + p["release_offset"][0], front + RELEASE_INTO_DRAWER + p["release_offset"][1]]
        )
        release = np.array([bowl_goal[0] + RIM_GRASP[0], bowl_goal[1], RELEASE_BOTTOM_Z + RIM_GRASP[2]])
        entry_y = max(
            info["regions"][MIDDLE_REGION][1] + ENTRY_FROM_MIDDLE_REGION_Y, front + ENTRY_FROM_FRONT_MIN
        )
        entry = np.array([release[0], entry_y, ENTRY_BOTTOM_Z + RIM_GRASP[2]])
        carry = np.array([release[0], entry_y, p["carry_z"]])
        after_release = release + np.array([0.0, 0.0, 0.12])

        tilt = push_quat(p["push_tilt"])
        push_x = cabinet_x + PUSH_SITE[0] + p["push_x_offset"]
        push_start = np.array([push_x, front + PUSH_SITE[1], PUSH_SITE[2]])
        pre_push = push_start + np.array([0.0, -0.04, 0.08])
        push_speed = p["push_speed"]

        def push_target(obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
            pos, _ = eef_pose(obs)
            return np.array([push_x, pos[1] + PUSH_LEAD, PUSH_SITE[2]]), tilt

        def closed(obs: dict, info: dict) -> bool:
            return info["articulations"][DRAWER_JOINT] > CLOSED_Q

        lift_off_handle = anchored(np.array([0.0, 0.0, 0.03]), tilt)
        back_off = anchored(np.array([0.0, -0.08, 0.10]), tilt)
        slow = 0.5 * speed
        bowl_stages = [
            Move("approach", fixed(above_grasp, down), OPEN, tolerance=0.02, max_speed=speed, obj=BOWL),
            Move("approach", fixed(pre_grasp, down), OPEN, tolerance=0.01, max_speed=speed, obj=BOWL),
            Move(
                "approach",
                fixed(grasp, down),
                OPEN,
                tolerance=0.004,
                max_speed=slow,
                stall_tolerance=0.006,
                obj=BOWL,
            ),
            Stage("grasp", fixed(grasp, down), CLOSE, steps=p["close_steps"], obj=BOWL),
            Move("lift", fixed(slow_lift, down), CLOSE, tolerance=0.008, max_speed=0.4 * speed, obj=BOWL),
            Move("lift", fixed(lift, down), CLOSE, tolerance=0.02, max_speed=speed, obj=BOWL),
            Move("transport", fixed(carry, down), CLOSE, tolerance=0.01, max_speed=speed, obj=BOWL),
            Move("place", fixed(entry, down), CLOSE, tolerance=0.006, max_speed=slow, obj=BOWL),
            Move(
                "place",
                fixed(release, down),
                CLOSE,
                tolerance=0.004,
                max_steps=60,
                max_speed=0.3 * speed,
                obj=BOWL,
            ),
            Stage("release", fixed(release, down), OPEN, steps=p["release_steps"], obj=BOWL),
            Move("retreat", fixed(after_release, down), OPEN, tolerance=0.02, max_speed=speed),
        ]
        drawer_stages = [
            Move("approach", fixed(after_release, tilt), CLOSE, tolerance=0.02, max_speed=speed, obj=DRAWER),
            Move("approach", fixed(pre_push, tilt), CLOSE, tolerance=0.01, max_speed=speed, obj=DRAWER),
            Move("approach", fixed(push_start, tilt), CLOSE, tolerance=0.005, max_speed=slow, obj=DRAWER),
            UntilStage(
                "push", push_target, CLOSE, max_steps=150, max_speed=push_speed, until=closed, obj=DRAWER
            ),
            Move("retreat", lift_off_handle, CLOSE, tolerance=0.006, max_speed=0.3 * speed, obj=DRAWER),
            Move("retreat", back_off, CLOSE, tolerance=0.02, max_speed=speed, obj=DRAWER),
        ]
        # a restart may find part of the job done
        bowl_in = in_region(info, BOWL, REGION)
        if bowl_in and info["articulations"][DRAWER_JOINT] > 0.0:
            return []
        return drawer_stages if bowl_in else bowl_stages + drawer_stages


def in_region(info: dict, obj: str, region: str) -> bool:
    """LIBERO's ``In(obj, region)``: the object's origin inside the region box (bottom lowered 1 cm)."""
    box = np.asarray(info["regions"][region])
    d = np.asarray(info["object_poses"][obj][:3]) - box[:3]
    return bool(np.all(np.abs(d[:2]) < box[3:5]) and -box[5] - 0.01 < d[2] < box[5])

"""Expert for task 9: the yellow-and-white mug into the microwave, then close the door.

The mug is grasped by its handle, which points at the robot, so the hand stays outside the
microwave while the mug goes in (the hand cannot enter: the opening is 14 cm tall). The mug is
carried to the opening low where the open door leaves room for the hand, over the door's top
otherwise, slid in and released. The door is closed by pushing its outer face with the side of
the hand, 10 cm from the hinge (farther out, the hand's end catches the door handle as the door
shuts, and the door springs back open when the hand leaves), stepping into the face at the
measured door angle each step; the hand backs off slowly once ``Close`` holds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from rcnf_gym.experts.base import Expert
from rcnf_gym.experts.mugs import (
    GRASP_STEPS,
    RELEASE_STEPS,
    HeldOffset,
    Move,
    at,
    finger_quat,
    handle_grasp,
    in_region,
    origin_to,
    pose_of,
    still,
)
from rcnf_gym.experts.primitives import CLOSE, OPEN, Stage, Target, eef_pose

MUG = "white_yellow_mug_1"
MICROWAVE = "microwave_1"
DOOR_JOINT = "microwave_1_microjoint"
REGION = "microwave_1_heating_region"
HINGE_IN_MICROWAVE = np.array([-0.1725, -0.088])  # door hinge axis (xy) in the microwave's body frame
DOOR_LENGTH = 0.26  # hinge to free edge
DOOR_THICKNESS = 0.025  # outer face distance from the hinge line
DOOR_DEPTH = 0.065  # outer face plus the handle, which stands out 4 cm near the free edge
DOOR_TOP = 1.1085
HAND_HALF = (0.104, 0.037)  # collision hand half-extent along / across the finger axis
HAND_FRONT = 0.035  # the hand's reach across the fingers (towards the microwave) at the top's height
CLOSED_Q = -0.003  # stop pushing once the door is past this (LIBERO's Close needs q > -0.005)
PUSH_HEIGHT = 0.99  # grip-site height while pushing the door
OVER_DOOR = 1.15  # grip-site height that clears the door's top (fingers reach 1 cm below the site)
APPROACH_HEIGHT = 1.17  # over the mug: the open fingers pass 5 cm above the door top on the way


def microwave_yaw(info: dict) -> float:
    _, quat = pose_of(info, MICROWAVE)
    return float(Rotation.from_quat(quat).as_euler("xyz")[2])


def hinge_xy(info: dict) -> np.ndarray:
    """World xy of the door's hinge axis."""
    pos, _ = pose_of(info, MICROWAVE)
    yaw = microwave_yaw(info)
    c, s = np.cos(yaw), np.sin(yaw)
    return pos[:2] + np.array([[c, -s], [s, c]]) @ HINGE_IN_MICROWAVE


def door_angle(info: dict) -> float:
    return float(info["articulations"][DOOR_JOINT])


def door_frame(info: dict, q: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors along the door (hinge -> free edge) and out of its outer face, at door angle ``q``."""
    a = microwave_yaw(info) + q
    return np.array([np.cos(a), np.sin(a)]), np.array([np.sin(a), -np.cos(a)])


def hand_standoff(out: np.ndarray, finger_yaw: float) -> float:
    """Distance from the grip site to the hand's surface facing along ``-out`` (box support function)."""
    f = np.array([np.cos(finger_yaw), np.sin(finger_yaw)])
    cos_phi = abs(float(out @ f))
    return HAND_HALF[0] * cos_phi + HAND_HALF[1] * np.sqrt(max(0.0, 1.0 - cos_phi**2))


def door_gap(info: dict, sites: np.ndarray, finger_yaw: float) -> float:
    """Smallest distance (m) between the hand's footprint at any of ``sites`` (xy) and the open door."""
    along, out = door_frame(info, door_angle(info))
    hinge = hinge_xy(info)
    r, t = np.meshgrid(np.linspace(0.0, DOOR_LENGTH, 27), np.linspace(0.0, DOOR_DEPTH, 7))
    door = hinge + r.reshape(-1, 1) * along + t.reshape(-1, 1) * out
    f = np.array([np.cos(finger_yaw), np.sin(finger_yaw)])
    across = np.array([-f[1], f[0]])
    gap = np.inf
    for site in np.atleast_2d(sites):
        rel = door - site[:2]
        dx = np.maximum(np.abs(rel @ f) - HAND_HALF[0], 0.0)
        dy = np.maximum(np.abs(rel @ across) - HAND_HALF[1], 0.0)
        gap = min(gap, float(np.min(np.hypot(dx, dy))))
    return gap


def from_here(delta: np.ndarray, quat: np.ndarray) -> Target:
    """Target ``delta`` away from where the grip site is when the stage starts (its first call)."""
    start: list[np.ndarray] = []

    def target(obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
        if not start:
            start.append(eef_pose(obs)[0] + np.asarray(delta, dtype=np.float64))
        return start[0], quat

    return target


@dataclass
class DoorPush(Move):
    """Push the door shut with the hand, ``radius`` from the hinge, along the door's arc.

    Each step the target is the grip site moved ``step`` into the door's face (along its measured
    inward normal), with the site pulled back to ``radius`` along the door: 2.5-3.5 cm while
    the door is wide open (full speed; the door turns ahead of the hand), easing to 4 mm over the
    last 0.4 rad so the door reaches its stop slowly. The hand's shape never enters the target,
    so it presses the face wherever that is. Done once ``q > CLOSED_Q``.
    """

    radius: float = 0.10
    quat: np.ndarray = field(default_factory=lambda: finger_quat(0.0))
    near_step: float = 0.004
    far_step: float = 0.03

    def __post_init__(self) -> None:
        self.target = self.push_target

    def push_target(self, obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
        q = door_angle(info)
        along, out = door_frame(info, q)
        site, _ = eef_pose(obs)
        step = self.near_step + (self.far_step - self.near_step) * min(1.0, abs(q) / 0.4)
        radial = float((site[:2] - hinge_xy(info)) @ along)
        xy = site[:2] - step * out + (self.radius - radial) * along
        return np.array([xy[0], xy[1], PUSH_HEIGHT]), self.quat

    def done(self, obs: dict, info: dict, elapsed: int) -> bool:
        return elapsed >= self.max_steps or door_angle(info) > CLOSED_Q


def push_start(info: dict, radius: float, finger_yaw: float, height: float) -> np.ndarray:
    """Grip site 2 cm off the door's outer face at ``radius`` from the hinge, at the door's present angle."""
    along, out = door_frame(info, door_angle(info))
    standoff = DOOR_THICKNESS + hand_standoff(out, finger_yaw) + 0.02
    xy = hinge_xy(info) + radius * along + standoff * out
    return np.array([xy[0], xy[1], height])


class MicrowaveExpert(Expert):
    """Task 9: ``In white_yellow_mug_1 microwave_1_heating_region`` and ``Close microwave_1``.

    The mug: handle grasp (fingers across the bar, along world x), carried with its bottom at
    0.97 to 12 cm in front of the release point (low if the hand clears the open door by 2 cm,
    else over the door's top), slid in, lowered to 0.948 and released as deep as the hand can go
    (its front 3.5 cm short of the microwave's top edge: the origin lands about 1.4 cm inside the
    heating region; the closing door pushes the mug 3-4 cm further in). The door: over its top to
    2 cm off its outer face, push along the arc until ``q > -0.003``, then back off slowly, out and
    towards the hinge.
    """

    task_indices = (9,)
    safe_height = 1.25

    def sample_params(self, rng: np.random.Generator) -> dict[str, Any]:
        params = super().sample_params(rng)
        params["speed"] = float(rng.uniform(0.75, 1.0))  # the episode is long; slower ones run out of time
        params["release_shift"] = rng.uniform(-0.006, 0.006, 2).round(5).tolist()
        params["push_radius"] = float(rng.uniform(0.09, 0.11))  # hand end clear of the door handle (0.2375)
        params["push_step"] = float(rng.uniform(0.025, 0.035))
        return params

    def plan(self, obs: dict, info: dict) -> list[Stage]:
        """Mug, then door; a restart skips the mug if it already rests inside, the door if it is shut."""
        stages: list[Stage] = []
        box = np.asarray(info["regions"][REGION], dtype=np.float64)
        if not in_region(info, MUG, REGION, box[2] - box[5] + 0.03):
            stages += self.mug_stages(obs, info)
        if door_angle(info) <= CLOSED_Q:
            stages += self.door_stages(info)
        return stages

    def mug_stages(self, obs: dict, info: dict) -> list[Stage]:
        p = self.params
        speed = float(p["speed"])
        noise = float(p["waypoint_noise"])
        grasp, finger_yaw = handle_grasp(info, MUG)
        grasp = grasp + np.asarray(p["approach_offset"], dtype=np.float64) * np.array([1.0, 1.0, 0.25])
        quat = finger_quat(finger_yaw)
        region = np.asarray(info["regions"][REGION], dtype=np.float64)
        shift = np.asarray(p["release_shift"], dtype=np.float64)
        mug_origin, _ = pose_of(info, MUG)
        held = grasp - mug_origin  # site minus origin once the mug hangs from the handle (about -0.064 in y)
        # deepest release that keeps the hand in front of the microwave's top (front edge = hinge line)
        front = float(hinge_xy(info)[1])
        release = np.array(
            [
                region[0] - 0.02 + shift[0],
                front - HAND_FRONT - held[1] + shift[1],
                region[2] - region[5] + 0.012,
            ]
        )
        entry = release + np.array([0.0, -0.12, 0.012])
        offset = HeldOffset(MUG)
        jitter = np.array([*self.rng.uniform(-noise, noise, 2), 0.0])
        above = np.array([grasp[0], grasp[1], APPROACH_HEIGHT]) + jitter
        lifted = np.array([grasp[0], grasp[1], entry[2] + held[2] + 0.01])
        path = np.linspace(lifted[:2], (entry + held)[:2], 12)
        low = door_gap(info, path, finger_yaw) > 0.02
        obj = MUG
        stages: list[Stage] = [
            Move(
                "approach",
                at(above, quat),
                OPEN,
                tolerance=0.015,
                angle_tolerance=0.1,
                max_speed=speed,
                obj=obj,
            ),
            Move(
                "approach",
                at(grasp, quat),
                OPEN,
                tolerance=0.004,
                max_steps=60,
                max_speed=0.7 * speed,
                obj=obj,
            ),
            Stage("grasp", at(grasp, quat), CLOSE, steps=GRASP_STEPS, obj=obj),
        ]
        if low:
            stages.append(
                Move("lift", at(lifted, quat), CLOSE, tolerance=0.015, max_speed=0.7 * speed, obj=obj)
            )
        else:  # over the door's top: the mug's bottom 4 cm above it
            high = np.array([*entry[:2], DOOR_TOP + 0.04])
            stages += [
                Move(
                    "lift",
                    at(grasp + np.array([0, 0, DOOR_TOP + 0.04 - mug_origin[2]]), quat),
                    CLOSE,
                    tolerance=0.02,
                    max_speed=speed,
                    obj=obj,
                ),
                Move(
                    "transport",
                    origin_to(offset, lambda o, i: high, quat),
                    CLOSE,
                    tolerance=0.02,
                    max_speed=speed,
                    obj=obj,
                ),
            ]
        stages += [
            Move(
                "transport",
                origin_to(offset, lambda o, i: entry, quat),
                CLOSE,
                tolerance=0.008,
                max_speed=speed,
                obj=obj,
            ),
            Move(
                "place",
                origin_to(offset, lambda o, i: release + np.array([0.0, 0.0, 0.01]), quat),
                CLOSE,
                tolerance=0.006,
                max_steps=40,
                max_speed=0.6 * speed,
                obj=obj,
            ),
            Move(
                "place",
                origin_to(offset, lambda o, i: release, quat),
                CLOSE,
                tolerance=0.004,
                max_steps=30,
                max_speed=0.4 * speed,
                obj=obj,
            ),
            Stage("release", still(quat), OPEN, steps=RELEASE_STEPS, obj=obj),
            Move(
                "retreat",
                from_here(np.array([0.0, -0.03, 0.04]), quat),
                OPEN,
                tolerance=0.01,
                max_speed=0.6 * speed,
                max_steps=30,
                obj=obj,
            ),
        ]
        return stages

    def door_stages(self, info: dict) -> list[Stage]:
        p = self.params
        speed = float(p["speed"])
        radius = float(p["push_radius"])
        finger_yaw = 0.0
        quat = finger_quat(finger_yaw)
        door = MICROWAVE

        def over_start(obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
            return push_start(info, radius, finger_yaw, OVER_DOOR), quat

        def rise_over(obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
            site, _ = eef_pose(obs)
            return np.array([site[0], site[1], OVER_DOOR]), quat

        def at_start(obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
            return push_start(info, radius, finger_yaw, PUSH_HEIGHT), quat

        return [
            Move("retreat", rise_over, OPEN, tolerance=0.02, max_speed=speed, obj=MUG),
            Move("approach", over_start, CLOSE, tolerance=0.02, max_speed=speed, obj=door),
            Move("approach", at_start, CLOSE, tolerance=0.008, max_speed=speed, obj=door),
            DoorPush(
                "push",
                at_start,
                CLOSE,
                max_steps=150,
                max_speed=speed,
                radius=radius,
                far_step=float(p["push_step"]),
                quat=quat,
                obj=door,
            ),
            BackOff("retreat", at_start, CLOSE, steps=20, max_speed=0.3 * speed, obj=door),
            Move(
                "retreat",
                from_here(np.array([0.0, 0.0, 0.12]), quat),
                CLOSE,
                tolerance=0.02,
                max_speed=speed,
                obj=door,
            ),
        ]


@dataclass
class BackOff(Move):
    """From where the push ended, slowly 2 cm out of the closed door's face and 3 cm towards the hinge."""

    goal: tuple[np.ndarray, np.ndarray] | None = None

    def __post_init__(self) -> None:
        self.target = self.back_target

    def back_target(self, obs: dict, info: dict) -> tuple[np.ndarray, np.ndarray]:
        if self.goal is None:
            site, quat = eef_pose(obs)
            along, out = door_frame(info, 0.0)
            goal = site.copy()
            goal[:2] += 0.02 * out - 0.03 * along
            self.goal = (goal, quat)
        return self.goal

"""Spatial Misalignment (book task): from ``t_anomaly`` the arm carries the book to a wrong compartment."""

from __future__ import annotations

from typing import Any

import numpy as np

from rcnf_gym.anomalies.base import Anomaly
from rcnf_gym.anomalies.scene import HoldTracker

COMPARTMENTS = ("left", "front", "right")


class SpatialMisalignment(Anomaly):
    """Book task: from ``t_anomaly`` the arm carries the book to a wrong compartment of the caddy.

    A small goal-reaching controller inside the anomaly overrides the policy: it carries the held
    book at a safe height over the ``compartment``'s region, lowers it until the book's origin is
    inside the region box (LIBERO's ``In``), then releases and retreats.

    Args:
        compartment: ``"left"``, ``"front"``, ``"right"``, or ``None`` to draw one per episode.
    """

    name = "spatial_misalignment"
    default_delay = (0, 15)
    carry_height = 1.20

    def __init__(self, delay: tuple[int, int] | None = None, compartment: str | None = None) -> None:
        super().__init__(delay)
        if compartment is not None and compartment not in COMPARTMENTS:
            raise ValueError(f"compartment={compartment!r}; expected one of {COMPARTMENTS} or None")
        self.fixed_compartment = compartment
        self.compartment = compartment or COMPARTMENTS[0]
        self.tracker = HoldTracker(lift=0.05)
        self.stage = "carry"
        self.stage_steps = 0

    @classmethod
    def applies_to(cls, task) -> bool:
        return "black_book_1" in task.object_names

    def reset(self, env, np_random) -> None:
        super().reset(env, np_random)
        self.compartment = self.fixed_compartment or COMPARTMENTS[int(np_random.integers(len(COMPARTMENTS)))]
        self.tracker.reset(env)
        self.stage, self.stage_steps = "carry", 0

    @property
    def region(self) -> str:
        return f"desk_caddy_1_{self.compartment}_contain_region"

    def triggered(self, env, obs, info, action) -> bool:
        name = self.tracker.held_and_lifted(env, obs, info)
        if name == "black_book_1":
            self.target = name
            return True
        return False

    def transform_action(self, env, action, obs, info) -> np.ndarray:
        from rcnf_gym.experts.primitives import pose_action

        eef = np.asarray(obs["robot_state"][9:12], dtype=np.float64)
        quat = np.asarray(obs["robot_state"][12:16], dtype=np.float64)
        box = info["regions"][self.region]
        book = info["object_poses"]["black_book_1"][:3]
        offset = eef - book  # keep the grasp: steer the book origin, not the hand
        self.stage_steps += 1
        if self.stage == "carry":
            goal = np.array([box[0] + offset[0], box[1] + offset[1], self.carry_height])
            if np.linalg.norm(goal[:2] - eef[:2]) < 0.01 or self.stage_steps > 120:
                self.stage, self.stage_steps = "lower", 0
            return pose_action(eef, quat, goal, quat, 1.0, max_speed=0.8)
        if self.stage == "lower":
            target_z = box[2] - 0.3 * box[5]  # origin in the lower part of the region box
            goal = np.array([box[0] + offset[0], box[1] + offset[1], target_z + offset[2]])
            if book[2] < box[2] or self.stage_steps > 120:
                self.stage, self.stage_steps = "release", 0
            return pose_action(eef, quat, goal, quat, 1.0, max_speed=0.4)
        if self.stage == "release":
            if self.stage_steps > 15:
                self.stage, self.stage_steps = "retreat", 0
            return np.array([0, 0, 0, 0, 0, 0, -1], np.float32)
        goal = np.array([eef[0], eef[1], self.carry_height + 0.05])
        return pose_action(eef, quat, goal, quat, -1.0, max_speed=0.5)

    def params(self) -> dict[str, Any]:
        return {**super().params(), "compartment": self.compartment}

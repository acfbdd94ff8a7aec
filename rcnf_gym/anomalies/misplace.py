"""Misplace: from ``t_anomaly`` the arm carries the held object to a wrong place on the table.

A small goal-reaching controller inside the anomaly overrides the policy through the env's adapter
(:meth:`~rcnf_gym.envs.adapter.RobotSceneAdapter.reach_action`), so it works under any policy and
on any robot family whose goal is a pose in ``info["object_poses"]`` (Fetch).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rcnf_gym.anomalies.scene import HoldTracker, HoldTriggered
from rcnf_gym.envs.adapter import adapter_for, eef_position


class Misplace(HoldTriggered):
    """From ``t_anomaly`` the held object is carried to a wrong place on the table, set down, released.

    Trigger: an object is held and lifted. The wrong place lies ``distance`` metres (drawn per
    episode) from the goal ``info["object_poses"][goal]`` in the table plane, inside ``workspace``
    (``(x_low, y_low, x_high, y_high)``); the object is lowered to the height it rested at before
    the lift, released, and the arm retreats upwards.

    Args:
        goal: the object-pose name of where the policy would put the object.
        distance: ``(low, high)`` metres from the goal.
        workspace: where on the table the object may be put.
        carry_height: metres above the resting height the object is carried at.

    >>> Misplace(distance=(0.15, 0.15)).distance_window
    (0.15, 0.15)
    """

    name = "misplace"
    default_delay = (0, 5)
    check = "at the episode's end the object lies at least 10 cm from the goal in the table plane"
    min_miss = 0.10

    def __init__(
        self,
        delay: tuple[int, int] | None = None,
        goal: str = "target",
        distance: tuple[float, float] = (0.12, 0.2),
        workspace: tuple[float, float, float, float] = (1.10, 0.45, 1.55, 1.05),
        carry_height: float = 0.12,
    ) -> None:
        super().__init__(delay)
        low, high = (float(d) for d in distance)
        if not 0 < low <= high:
            raise ValueError(f"distance={distance!r}; expected (low, high) metres with 0 < low <= high")
        x0, y0, x1, y1 = (float(w) for w in workspace)
        if not (x0 < x1 and y0 < y1):
            raise ValueError(
                f"workspace={workspace!r}; expected (x_low, y_low, x_high, y_high) with low < high"
            )
        self.goal_name, self.distance_window = goal, (low, high)
        self.workspace, self.carry_height = (x0, y0, x1, y1), float(carry_height)
        self.tracker = HoldTracker()
        self.place = np.zeros(3)
        self.draw = (0.0, 0.0)
        self.stage, self.stage_steps = "carry", 0
        self.last: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self, env, np_random) -> None:
        super().reset(env, np_random)
        self.tracker.reset(env)
        self.adapter = adapter_for(env)
        self.draw = (float(np_random.uniform(*self.distance_window)), float(np_random.uniform(0, 2 * np.pi)))
        self.stage, self.stage_steps = "carry", 0
        self.last = None

    def start(self, env, obs, info) -> None:
        poses = info["object_poses"]
        if self.goal_name not in poses:
            raise ValueError(f"goal={self.goal_name!r} not in info['object_poses'] (keys {sorted(poses)})")
        self.place = self.wrong_place(poses[self.goal_name][:3], self.tracker.rest_z[self.target])
        self.stage, self.stage_steps = "carry", 0

    def wrong_place(self, goal: np.ndarray, rest_z: float) -> np.ndarray:
        """The drawn distance from the goal, in the first of eight directions (from the drawn one)
        whose point, kept inside the workspace, is still that far away."""
        dist, angle = self.draw
        x0, y0, x1, y1 = self.workspace
        best = None
        for k in range(8):
            a = angle + k * np.pi / 4
            xy = np.clip(goal[:2] + dist * np.array([np.cos(a), np.sin(a)]), [x0, y0], [x1, y1])
            if best is None or np.linalg.norm(xy - goal[:2]) > np.linalg.norm(best - goal[:2]):
                best = xy
            if np.linalg.norm(xy - goal[:2]) >= dist - 1e-9:
                break
        return np.array([best[0], best[1], rest_z])

    def transform_action(self, env, action, obs, info) -> np.ndarray:
        eef = eef_position(obs)
        held = info["object_poses"][self.target][:3]
        offset = eef - held  # keep the grasp: steer the object, not the hand
        self.stage_steps += 1
        above = self.place + np.array([0, 0, self.carry_height])
        if self.stage == "carry":
            if np.linalg.norm(above - held) < 0.015 or self.stage_steps > 60:
                self.stage, self.stage_steps = "lower", 0
            return self.adapter.reach_action(obs, above + offset, close=True)
        if self.stage == "lower":
            if held[2] < self.place[2] + 0.01 or self.stage_steps > 40:
                self.stage, self.stage_steps = "release", 0
            return self.adapter.reach_action(obs, self.place + offset, close=True, max_speed=0.5)
        if self.stage == "release":
            if self.stage_steps > 6:
                self.stage, self.stage_steps = "retreat", 0
            return self.adapter.reach_action(obs, eef, close=False)
        return self.adapter.reach_action(obs, eef + np.array([0, 0, 0.1]), close=False, max_speed=0.5)

    def after_step(self, env, obs, info) -> None:
        self.last = (
            np.asarray(info["object_poses"][self.target][:3]),
            np.asarray(info["object_poses"][self.goal_name][:3]),
        )

    def outcome(self, env) -> dict[str, Any]:
        if self.last is None:
            return {"verified": None}
        held, goal = self.last
        miss = float(np.linalg.norm(held[:2] - goal[:2]))
        return {"verified": bool(miss >= self.min_miss), "miss_m": round(miss, 4)}

    def params(self) -> dict[str, Any]:
        return {
            **super().params(),
            "distance": round(self.draw[0], 4),
            "place": np.round(self.place, 4).tolist(),
        }

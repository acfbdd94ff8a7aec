"""Gripper Open: from the moment the policy would grasp, the gripper command is forced open."""

from __future__ import annotations

from typing import Any

import numpy as np

from rcnf_gym.anomalies.base import Anomaly
from rcnf_gym.anomalies.scene import HeightTrace, SceneProbe, probe_for
from rcnf_gym.envs.adapter import eef_position


class GripperOpen(Anomaly):
    """From the moment the policy would grasp, the gripper command is forced open.

    Trigger: the policy commands the gripper closed while the grip site is within ``near`` metres
    of a movable object of interest. The object is never lifted while the arm goes on.

    Outcome check: the target never rises ``max_rise`` (1 cm) above its height at ``t_anomaly``.

    >>> GripperOpen(near=0.05).near
    0.05
    """

    name = "gripper_open"
    check = "the object never rises 1 cm above its height at t_anomaly"
    max_rise = 0.01

    def __init__(self, delay: tuple[int, int] | None = None, near: float = 0.07) -> None:
        super().__init__(delay)
        self.near = near
        self.probe: SceneProbe | None = None
        self.trace = HeightTrace()

    def reset(self, env, np_random) -> None:
        super().reset(env, np_random)
        self.probe = probe_for(env, self.probe)
        self.trace = HeightTrace()

    def triggered(self, env, obs, info, action) -> bool:
        name, dist = self.probe.nearest(eef_position(obs))
        if self.probe.gripper_closing(action) and dist < self.near:
            self.target = name
            return True
        return False

    def start(self, env, obs, info) -> None:
        self.trace.begin(info, self.target)

    def transform_action(self, env, action, obs, info) -> np.ndarray:
        return self.probe.open_gripper(action)

    def after_step(self, env, obs, info) -> None:
        self.trace.record(info, self.target)

    def outcome(self, env) -> dict[str, Any]:
        if self.trace.start_z is None:
            return {"verified": None}
        rise = self.trace.rise()
        return {"verified": bool(rise < self.max_rise), "rise_m": round(rise, 4)}

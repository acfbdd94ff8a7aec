"""Anomalies a test imports by module path (``user_anomalies:Name``), as a user's own would be."""

from __future__ import annotations

from rcnf_gym.anomalies import GripperOpen


class ImpossibleGripperOpen(GripperOpen):
    """Gripper Open whose outcome check can never hold (the object would have to sink 1 m)."""

    name = "impossible_gripper_open"
    max_rise = -1.0

"""Gymnasium wrappers: anomaly injection (and, with later issues, monitoring and recovery)."""

from rcnf_gym.wrappers.anomalies import (
    ANOMALIES,
    Anomaly,
    GripperOpen,
    Slippage,
    SpatialMisalignment,
    make_anomaly,
)
from rcnf_gym.wrappers.anomaly_injection import AnomalyInjectionWrapper

__all__ = [
    "ANOMALIES",
    "Anomaly",
    "AnomalyInjectionWrapper",
    "GripperOpen",
    "Slippage",
    "SpatialMisalignment",
    "make_anomaly",
]

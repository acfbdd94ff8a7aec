"""Gymnasium wrappers: anomaly injection, detector monitoring (and, with a later issue, recovery)."""

from rcnf_gym.wrappers.anomalies import (
    ANOMALIES,
    Anomaly,
    GripperOpen,
    Slippage,
    SpatialMisalignment,
    make_anomaly,
)
from rcnf_gym.wrappers.anomaly_injection import AnomalyInjectionWrapper
from rcnf_gym.wrappers.monitor import RCNFMonitorWrapper, VectorRCNFMonitor

__all__ = [
    "ANOMALIES",
    "Anomaly",
    "AnomalyInjectionWrapper",
    "GripperOpen",
    "Slippage",
    "SpatialMisalignment",
    "make_anomaly",
    "RCNFMonitorWrapper",
    "VectorRCNFMonitor",
]

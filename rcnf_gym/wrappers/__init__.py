"""Gymnasium wrappers: anomaly injection, detector monitoring, recovery handlers."""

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
from rcnf_gym.wrappers.recovery import ReplanWrapper, StateRollbackWrapper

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
    "ReplanWrapper",
    "StateRollbackWrapper",
]

"""Gymnasium wrappers: anomaly injection, detector monitoring, recovery handlers.

The anomaly classes live in :mod:`rcnf_gym.anomalies`; the built-in ones are re-exported here.

The stable-baselines3 pieces (``SB3RCNFMonitor``, ``SB3AnomalyPenalty``, ``SB3Policy``,
``sb3_policy_factory``, from :mod:`rcnf_gym.wrappers.sb3`) load on first access, so importing this
package does not import SB3 or torch.
"""

from rcnf_gym.anomalies import (
    ANOMALIES,
    Anomaly,
    GripperOpen,
    Misplace,
    Slippage,
    SpatialMisalignment,
    make_anomaly,
)
from rcnf_gym.wrappers.anomaly_injection import AnomalyInjectionWrapper
from rcnf_gym.wrappers.monitor import RCNFMonitorWrapper, VectorRCNFMonitor
from rcnf_gym.wrappers.recovery import ReplanWrapper, StateRollbackWrapper

SB3_NAMES = ("SB3RCNFMonitor", "SB3AnomalyPenalty", "SB3Policy", "SB3PolicyFactory", "sb3_policy_factory")

__all__ = [
    "ANOMALIES",
    "Anomaly",
    "AnomalyInjectionWrapper",
    "GripperOpen",
    "Misplace",
    "Slippage",
    "SpatialMisalignment",
    "make_anomaly",
    "RCNFMonitorWrapper",
    "VectorRCNFMonitor",
    "ReplanWrapper",
    "StateRollbackWrapper",
    *SB3_NAMES,
]


def __getattr__(name: str):
    if name in SB3_NAMES:  # lazily: stable-baselines3 imports torch
        from rcnf_gym.wrappers import sb3

        return getattr(sb3, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

"""Anomalies: the hook contract, the built-in families, and the registry that finds them by name.

One module per family; :mod:`~rcnf_gym.anomalies.base` has the contract a user anomaly follows,
:mod:`~rcnf_gym.anomalies.registry` how it is found (``register``, the ``rcnf_gym.anomalies``
entry-point group, ``"module:Class"`` paths).
"""

from rcnf_gym.anomalies.base import Anomaly, NoAnomaly
from rcnf_gym.anomalies.fixture_change import FixtureChange
from rcnf_gym.anomalies.freeze import Freeze
from rcnf_gym.anomalies.gripper_open import GripperOpen
from rcnf_gym.anomalies.misplace import Misplace
from rcnf_gym.anomalies.push import Push
from rcnf_gym.anomalies.registry import (
    ANOMALIES,
    BUILT_IN,
    anomaly_class,
    anomaly_spec,
    available,
    build_anomaly,
    make_anomaly,
    register,
)
from rcnf_gym.anomalies.relocate import Relocate
from rcnf_gym.anomalies.slippage import Slippage
from rcnf_gym.anomalies.spatial_misalignment import COMPARTMENTS, SpatialMisalignment

for _cls in (GripperOpen, Slippage, SpatialMisalignment, Misplace, Freeze, Push, Relocate, FixtureChange):
    register(_cls)
    BUILT_IN.add(_cls.name)

__all__ = [
    "ANOMALIES",
    "COMPARTMENTS",
    "Anomaly",
    "FixtureChange",
    "Freeze",
    "GripperOpen",
    "Misplace",
    "NoAnomaly",
    "Push",
    "Relocate",
    "Slippage",
    "SpatialMisalignment",
    "anomaly_class",
    "anomaly_spec",
    "available",
    "build_anomaly",
    "make_anomaly",
    "register",
]

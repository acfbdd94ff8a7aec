"""Finding anomalies by name: the registry, the ``rcnf_gym.anomalies`` entry-point group, module paths.

An anomaly can be named in four ways wherever one is accepted (``AnomalyInjectionWrapper``,
``gym.make(..., anomaly=...)``, ``build-benchmark --anomalies``, ``evaluate --live``):

- a registered name (``"slippage"``; spellings such as ``"Slippage"`` or ``"gripper-open"`` too);
- a ``"module:Class"`` path, imported on use (so spawned worker processes find a user's class);
- an :class:`~rcnf_gym.anomalies.base.Anomaly` subclass, or an instance of one.

A package makes its anomalies known by name through an entry point::

    [project.entry-points."rcnf_gym.anomalies"]
    wobble = "my_package.anomalies:Wobble"

>>> anomaly_class("gripper-open").__name__, anomaly_class("rcnf_gym.anomalies.slippage:Slippage").name
('GripperOpen', 'slippage')
"""

from __future__ import annotations

import importlib
import re
from importlib.metadata import entry_points
from typing import Any

from rcnf_gym.anomalies.base import Anomaly, NoAnomaly

ENTRY_POINT_GROUP = "rcnf_gym.anomalies"
ANOMALIES: dict[str, type[Anomaly]] = {}
"""registered name -> class (the built-in families, :func:`register` calls, loaded entry points)"""
_entry_points_loaded = False


def normalise(name: str) -> str:
    """The registry key of a spelling: ``"GripperOpen"``, ``"gripper-open"`` -> ``"gripper_open"``.

    >>> normalise("FixtureChange"), normalise("fixture-change"), normalise("slippage")
    ('fixture_change', 'fixture_change', 'slippage')
    """
    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", str(name).strip()).lower().replace("-", "_")


def register(cls: type[Anomaly]) -> type[Anomaly]:
    """Register an :class:`Anomaly` subclass under its ``name`` (usable as a class decorator).

    Registering the same class again is allowed; another class under a taken name is an error.
    """
    if not (isinstance(cls, type) and issubclass(cls, Anomaly)) or cls is NoAnomaly:
        raise TypeError(f"register({cls!r}): expected a subclass of rcnf_gym.anomalies.Anomaly")
    key = normalise(cls.name)
    if not key or cls.name == Anomaly.name:
        raise ValueError(f"{cls.__qualname__}.name={cls.name!r}; set a name of its own to register it")
    known = ANOMALIES.get(key)
    if known is not None and known is not cls and _path(known) != _path(cls):
        raise ValueError(f"anomaly name {key!r} is taken by {_path(known)}; {_path(cls)} needs another name")
    ANOMALIES[key] = cls
    return cls


def available() -> list[str]:
    """Every registered name, entry points included."""
    _load_entry_points()
    return sorted(ANOMALIES)


def anomaly_class(spec: str | type[Anomaly]) -> type[Anomaly]:
    """The class a name, ``"module:Class"`` path or class stands for; a clear error otherwise."""
    if isinstance(spec, type):
        if not issubclass(spec, Anomaly):
            raise TypeError(
                f"anomaly {spec!r} is not a subclass of rcnf_gym.anomalies.Anomaly; {_accepted()}"
            )
        return spec
    if not isinstance(spec, str):
        raise TypeError(f"anomaly {spec!r} ({type(spec).__name__}); {_accepted()}")
    if ":" in spec:
        return _import_path(spec)
    key = normalise(spec)
    if key not in ANOMALIES:
        _load_entry_points()
    if key not in ANOMALIES:
        raise ValueError(f"unknown anomaly {spec!r}; {_accepted()}")
    return ANOMALIES[key]


def make_anomaly(anomaly: str | type[Anomaly] | Anomaly, **kwargs: Any) -> Anomaly:
    """An anomaly instance from a name, a ``"module:Class"`` path, a class, or as given.

    >>> make_anomaly("slippage").name, make_anomaly("spatial_misalignment", compartment="left").compartment
    ('slippage', 'left')
    """
    if isinstance(anomaly, Anomaly):
        if kwargs:
            raise ValueError(f"anomaly kwargs {sorted(kwargs)} given with an Anomaly instance")
        return anomaly
    return anomaly_class(anomaly)(**kwargs)


def build_anomaly(anomaly: str | type[Anomaly] | Anomaly | None, **kwargs: Any) -> Anomaly:
    """:func:`make_anomaly`, plus ``None`` or ``""`` for :class:`NoAnomaly` (a normal episode).

    >>> build_anomaly(None).name, build_anomaly("slippage", delay=(0, 3)).delay_window
    ('', (0, 3))
    """
    if anomaly is None or anomaly == "":
        if kwargs:
            raise ValueError(f"anomaly kwargs {sorted(kwargs)} given for no anomaly (anomaly={anomaly!r})")
        return NoAnomaly()
    return make_anomaly(anomaly, **kwargs)


def anomaly_spec(anomaly: str | type[Anomaly] | Anomaly | None) -> str:
    """A string that names ``anomaly`` in another process: its registered name when that resolves
    to the same class there (built-in or entry point), else its ``"module:Class"`` path.

    >>> anomaly_spec("Slippage"), anomaly_spec(None)
    ('slippage', '')
    """
    if anomaly is None or anomaly == "":
        return ""
    if isinstance(anomaly, str):
        cls = anomaly_class(anomaly)
        return anomaly if ":" in anomaly else normalise(cls.name)
    cls = type(anomaly) if isinstance(anomaly, Anomaly) else anomaly_class(anomaly)
    key = normalise(cls.name)
    if key in BUILT_IN or key in _entry_point_names():
        if ANOMALIES.get(key) is cls:
            return key
    if cls.__module__ == "__main__" or "<locals>" in cls.__qualname__:
        raise ValueError(
            f"anomaly {cls.__qualname__} is defined in {cls.__module__!r}"
            f"{' inside a function' if '<locals>' in cls.__qualname__ else ''}, which worker processes cannot "
            "import; move it into a module of its own and name it as 'module:Class'"
        )
    return _path(cls)


def _path(cls: type) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


def _accepted() -> str:
    return (
        f"expected a registered name (one of {available()}), a 'module:Class' path, "
        "or a subclass or instance of rcnf_gym.anomalies.Anomaly"
    )


def _import_path(spec: str) -> type[Anomaly]:
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise ValueError(
            f"anomaly path {spec!r}; expected 'module:Class', e.g. 'my_package.anomalies:Wobble'"
        )
    try:
        module = importlib.import_module(module_name)
    except Exception as err:
        raise ValueError(
            f"anomaly {spec!r}: cannot import module {module_name!r} ({type(err).__name__}: {err})"
        ) from err
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"anomaly {spec!r}: module {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    if not (isinstance(obj, type) and issubclass(obj, Anomaly)):
        raise ValueError(f"anomaly {spec!r} is {obj!r}, not a subclass of rcnf_gym.anomalies.Anomaly")
    if obj is NoAnomaly:
        raise ValueError(f"anomaly {spec!r} is the anomaly of a normal episode; pass None or '' for that")
    return obj


def _entry_point_names() -> set[str]:
    return {normalise(ep.name) for ep in entry_points(group=ENTRY_POINT_GROUP)}


def _load_entry_points() -> None:
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        key = normalise(ep.name)
        if key in ANOMALIES:
            continue
        try:
            cls = ep.load()
        except Exception as err:
            raise ValueError(
                f"entry point {ep.name!r} = {ep.value!r} of group {ENTRY_POINT_GROUP!r} does not load "
                f"({type(err).__name__}: {err})"
            ) from err
        if not (isinstance(cls, type) and issubclass(cls, Anomaly)):
            raise TypeError(f"entry point {ep.name!r} = {ep.value!r} is not an Anomaly subclass")
        ANOMALIES[key] = cls


BUILT_IN: set[str] = set()
"""the names of the families rcnf-gym ships (filled by :mod:`rcnf_gym.anomalies`)"""

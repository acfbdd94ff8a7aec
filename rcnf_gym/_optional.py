"""Optional dependencies, each behind a named extra: importing a piece without it says what to install.

=====================  ==========================  =====================================
extra                  brings                      needed by
=====================  ==========================  =====================================
``sb3``                stable-baselines3           :mod:`rcnf_gym.wrappers.sb3` (``SB3RCNFMonitor``, ...)
``ray``                Ray                         ``evaluate --backend ray`` (:class:`~rcnf_gym.eval.backends.RayBackend`)
``deploy``             ONNX Runtime, onnx          ``rcnf-gym export``, exported detectors (:mod:`~rcnf_gym.detectors.onnx_detector`)
``test``               pytest, ruff, and all three the test suite
=====================  ==========================  =====================================

>>> require("json", extra="sb3").__name__
'json'
>>> require("no_such_module_here", extra="sb3", what="SB3RCNFMonitor")
Traceback (most recent call last):
...
rcnf_gym._optional.MissingExtraError: SB3RCNFMonitor needs stable-baselines3 (module 'no_such_module_here'), which is not installed: pip install 'rcnf-gym[sb3]'
"""

from __future__ import annotations

import importlib
from types import ModuleType

from rcnf_gym.errors import UserError

EXTRAS: dict[str, str] = {"sb3": "stable-baselines3", "ray": "Ray", "deploy": "ONNX Runtime"}
"""Each optional extra and the distribution it brings (``pyproject.toml``'s ``optional-dependencies``)."""


class MissingExtraError(UserError, ImportError):
    """An optional piece imported without the extra that brings its dependency (like gymnasium's
    ``DependencyNotInstalled``); an ``ImportError``, so ``except ImportError`` keeps working."""

    def __init__(self, message: str, module: str, extra: str) -> None:
        super().__init__(message)
        self.name, self.extra = module, extra


def install_hint(extra: str) -> str:
    """The command that installs an extra.

    >>> install_hint("ray")
    "pip install 'rcnf-gym[ray]'"
    """
    if extra not in EXTRAS:
        raise ValueError(f"extra={extra!r}; expected one of {sorted(EXTRAS)}")
    return f"pip install 'rcnf-gym[{extra}]'"


def require(module: str, extra: str, what: str = "", alternative: str = "") -> ModuleType:
    """``import module``, or a :class:`MissingExtraError` naming the extra to install (``what``: the
    piece that needs it, default the module; ``alternative``: another way, appended after ", or")."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        if getattr(err, "name", None) not in (None, module) and not module.startswith(f"{err.name}."):
            raise  # the module is there but something it imports is broken: not a missing extra
        message = (
            f"{what or module} needs {EXTRAS[extra]} (module {module!r}), which is not installed: "
            f"{install_hint(extra)}" + (f", or {alternative}" if alternative else "")
        )
        raise MissingExtraError(message, module, extra) from err

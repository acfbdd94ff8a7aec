"""Package attributes that import their module on first use (PEP 562), so importing a package
stays light while its public names are one import away.

>>> getattr_, dir_ = lazy_exports("rcnf_gym.envs", {"resolve_task": "tasks"}, {"x": 1})
>>> getattr_("resolve_task").__name__, "resolve_task" in dir_()
('resolve_task', True)
>>> getattr_("nope")
Traceback (most recent call last):
...
AttributeError: module 'rcnf_gym.envs' has no attribute 'nope'
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(
    package: str, names: Mapping[str, str], namespace: dict[str, Any]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """A module ``__getattr__`` and ``__dir__`` for ``package``: ``names`` maps each lazy name to
    the submodule that defines it; a name once found is stored in ``namespace`` (the package's
    ``globals()``), so later lookups are plain attribute reads."""

    def __getattr__(name: str) -> Any:
        module = names.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(names))

    return __getattr__, __dir__

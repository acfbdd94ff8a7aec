"""Typed user errors: what bad input raises anywhere in rcnf-gym.

Every error here is the user's to fix (a bad value, a missing or corrupt file, a file of the wrong
kind, an output that cannot be written, a device that is not there, flags that conflict). The
``rcnf-gym`` command reports each as one line ``rcnf-gym: error: <message>`` with exit status 2;
anything else is a bug and keeps its traceback. Each class also derives from the builtin exception
that Python code would expect (``ValueError``, ``FileNotFoundError``, ``KeyError``, ...), so
``except ValueError`` keeps working.

The message names the bad value and what was expected:

>>> raise BadValueError("--workers", 0, "an integer >= 1")
Traceback (most recent call last):
...
rcnf_gym.errors.BadValueError: --workers: got 0, expected an integer >= 1
>>> str(UnknownNameError("task", "pick_up_the_moon", ["0", "1", "all"]))
"task: unknown name 'pick_up_the_moon'; expected one of: 0, 1, all"
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any


class UserError(Exception):
    """Base of every error caused by the user's input (reported without a traceback)."""

    def __str__(self) -> str:  # KeyError quotes its argument; a user error reads as a sentence
        return str(self.args[0]) if self.args else ""


class BadValueError(UserError, ValueError):
    """A value (a flag, an argument, an array's shape or content) outside what is accepted."""

    def __init__(self, what: str, value: Any, expected: str) -> None:
        super().__init__(f"{what}: got {value!r}, expected {expected}")
        self.what, self.value, self.expected = what, value, expected


class UnknownNameError(UserError, KeyError):
    """A name (task, env id, detector kind, anomaly) that is not registered."""

    def __init__(self, what: str, name: Any, known: Iterable[Any]) -> None:
        known = [str(k) for k in known]
        super().__init__(f"{what}: unknown name {name!r}; expected one of: {', '.join(known)}")
        self.what, self.name, self.known = what, name, known


class MissingFileError(UserError, FileNotFoundError):
    """An input file or run folder that does not exist."""

    def __init__(self, path: Any, expected: str = "an existing file") -> None:
        super().__init__(f"{path}: no such file; expected {expected}")
        self.path = path


class CorruptFileError(UserError, ValueError):
    """An input file that exists but cannot be read as what it claims to be (truncated, not HDF5, ...)."""

    def __init__(self, path: Any, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = path


class WrongFileKindError(UserError, ValueError):
    """A readable file of the wrong kind (demonstrations where a benchmark is expected, 32 points
    where the file holds 64, ...)."""

    def __init__(self, path: Any, found: str, expected: str) -> None:
        super().__init__(f"{path}: {found}, expected {expected}")
        self.path, self.found, self.expected = path, found, expected


class IncompatibleEnvError(UserError, ValueError):
    """An env that does not give what a wrapper needs (an observation key, an info key)."""

    def __init__(self, env: Any, found: str, expected: str) -> None:
        super().__init__(f"{env}: {found}; expected {expected}")
        self.env, self.found, self.expected = env, found, expected


class OutputError(UserError, OSError):
    """An output path that cannot be written (a directory where a file goes, no permission, ...)."""

    def __init__(self, path: Any, problem: str) -> None:
        super().__init__(f"{path}: cannot write output: {problem}")
        self.path = path


class DeviceError(UserError, RuntimeError):
    """A torch device that is unknown or not available on this machine."""

    def __init__(self, device: Any, problem: str) -> None:
        super().__init__(f"--device {device}: {problem}")
        self.device = device


class ConflictingOptionsError(UserError, ValueError):
    """Options that do not go together (a flag that does not apply to the chosen mode, a detector
    name used twice)."""


def check_positive_int(what: str, value: Any, minimum: int = 1) -> int:
    """``value`` as an int >= ``minimum``, or a :class:`BadValueError` naming ``what``.

    >>> check_positive_int("--workers", 2)
    2
    >>> check_positive_int("--steps", -5)
    Traceback (most recent call last):
    ...
    rcnf_gym.errors.BadValueError: --steps: got -5, expected an integer >= 1
    """
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or int(value) != value
        or value < minimum
    ):
        raise BadValueError(what, value, f"an integer >= {minimum}")
    return int(value)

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
from pathlib import Path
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


class NotCalibratedError(UserError, RuntimeError):
    """A detector used where thresholds are needed before it was calibrated."""

    def __init__(self, path: Any, hint: str = "") -> None:
        super().__init__(
            f"{path}: the detector has no thresholds; expected a calibrated detector"
            + (f" ({hint})" if hint else "")
        )
        self.path = path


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


def check_fraction(what: str, value: Any) -> float:
    """``value`` as a float strictly between 0 and 1 (a calibration level), or a :class:`BadValueError`.

    >>> check_fraction("--alpha", 0.05)
    0.05
    >>> check_fraction("--alpha", 2)
    Traceback (most recent call last):
    ...
    rcnf_gym.errors.BadValueError: --alpha: got 2, expected a number in (0, 1)
    """
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value < 1:
        raise BadValueError(what, value, "a number in (0, 1)")
    return float(value)


def check_output(path: Any, *, directory: bool = False, what: str = "--out") -> Path:
    """Check, before any work, that ``path`` can be written: a file (or, with ``directory``, a
    folder) that is not the other kind, under no file, in a folder this process can write to.

    Nothing is created (a probe file in the nearest existing folder is made and removed at once).

    >>> check_output("runs/x/results.json").as_posix()
    'runs/x/results.json'
    >>> check_output("rcnf_gym/errors.py/out.h5")
    Traceback (most recent call last):
    ...
    rcnf_gym.errors.OutputError: --out rcnf_gym/errors.py/out.h5: cannot write output: ...
    """
    import os
    import tempfile

    path = Path(path)
    label = f"{what} {path}" if what else str(path)
    if path.exists():
        if directory and not path.is_dir():
            raise OutputError(label, "it is a file; expected a folder (or a path that does not exist yet)")
        if not directory and path.is_dir():
            raise OutputError(label, "it is a folder; expected a file path")
    parent = path if directory and path.is_dir() else path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(label, f"{parent} is a file, so nothing can be created under it")
    try:  # os.access says yes to root on read-only file systems: try it
        fd, probe = tempfile.mkstemp(prefix=".rcnf-gym-probe-", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise OutputError(label, f"the folder {parent} is not writable ({err.strerror or err})") from err
    if path.is_file() and not os.access(path, os.W_OK):
        raise OutputError(label, "the file exists and is read-only")
    return path


def check_device(device: Any) -> str:
    """``device`` if torch can use it here (``cpu``, ``cuda``, ``cuda:1``, ``mps``), else a
    :class:`DeviceError` saying what is available. Imports torch.

    >>> check_device("cpu")
    'cpu'
    >>> check_device("foo")
    Traceback (most recent call last):
    ...
    rcnf_gym.errors.DeviceError: --device foo: not a torch device; expected cpu, cuda, cuda:N or mps
    """
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError, ValueError) as err:
        raise DeviceError(device, "not a torch device; expected cpu, cuda, cuda:N or mps") from err
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise DeviceError(device, "torch sees no CUDA device on this machine; expected --device cpu")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise DeviceError(device, f"this machine has {torch.cuda.device_count()} CUDA device(s)")
    elif dev.type == "mps" and not torch.backends.mps.is_available():
        raise DeviceError(device, "MPS is not available on this machine; expected --device cpu")
    elif dev.type not in ("cpu", "cuda", "mps"):
        raise DeviceError(device, f"device type {dev.type!r} is not supported; expected cpu, cuda or mps")
    return str(device)

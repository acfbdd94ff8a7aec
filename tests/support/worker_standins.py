"""Cheap work for the worker-lifetime tests: each unit writes its process id to a file, then sleeps.

Spawned workers import this module by name (the tests put ``tests/support`` on ``PYTHONPATH``).
"""

from __future__ import annotations

import ctypes
import os
import signal
import threading
import time
from pathlib import Path

from rcnf_gym._workers import PR_SET_PDEATHSIG, _watch_parent

SLEEP_S = 120.0


def _report(folder: str | Path) -> None:
    tmp = Path(folder) / f".{os.getpid()}.tmp"
    tmp.write_text(str(os.getpid()))
    os.replace(tmp, Path(folder) / f"{os.getpid()}.pid")


def pid_then_sleep(folder: str, item: object = None) -> None:
    """A backend unit ``(shared, item)``: report, then outlive any test."""
    _report(folder)
    time.sleep(SLEEP_S)


def collect_one_standin(
    job,
    parts_dir: str,
    env_kwargs: dict,
    keep_unverified: bool = False,
    policy: str | None = None,
    keep_failures: bool = False,
) -> dict:
    """Stands in for :func:`rcnf_gym.data.worker.collect_one` (same arguments), without a scene."""
    _report(parts_dir)
    time.sleep(SLEEP_S)
    return {}


def pid_then_sleep_polling(folder: str, item: object = None) -> None:
    """As :func:`pid_then_sleep`, but with the kernel's death signal disarmed and the fallback
    (a thread that polls the parent's id) armed instead, as where ``prctl`` is unavailable."""
    ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, 0, 0, 0, 0)
    threading.Thread(target=_watch_parent, args=(os.getppid(), signal.SIGTERM, 0.2), daemon=True).start()
    pid_then_sleep(folder, item)

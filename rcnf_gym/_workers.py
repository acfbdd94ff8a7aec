"""Worker processes that die with their parent, and the process pool every parallel job uses.

A worker of ``collect --workers N`` holds a 2 GB scene; if the parent is killed (SIGKILL, the OOM
killer, a closed terminal) nothing tells the worker, and it would wait on its task queue forever.
:func:`exit_with_parent` fixes that for the process it runs in: on Linux the kernel sends it
SIGTERM when the parent dies (``prctl(PR_SET_PDEATHSIG)``); elsewhere a daemon thread checks every
second whether the parent is still there and ends the process when it is not.

>>> from rcnf_gym._workers import process_pool
>>> with process_pool(1) as pool:
...     pool.submit(divmod, 7, 2).result()
(3, 1)
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
POLL_S = 1.0


def exit_with_parent(sig: int = signal.SIGTERM, poll_s: float = POLL_S) -> str:
    """Make this process end when its parent dies; returns how: ``"prctl"`` or ``"poll"``.

    Call it first thing in a worker (a pool initializer). The kernel's death signal fires when the
    thread that started this process exits, so pools are started from the main thread here.
    """
    parent = os.getppid()
    how = "poll"
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0:
                how = "prctl"
        except (OSError, AttributeError):
            pass
    if how == "poll":
        threading.Thread(
            target=_watch_parent, args=(parent, sig, poll_s), name="rcnf-gym-parent-watch", daemon=True
        ).start()
    if os.getppid() != parent:  # the parent died before the signal was armed
        os.kill(os.getpid(), sig)
    return how


def _watch_parent(parent: int, sig: int, poll_s: float) -> None:
    while os.getppid() == parent:
        time.sleep(poll_s)
    os.kill(os.getpid(), sig)


def _init_worker(initializer: Callable[[], object] | None) -> None:
    exit_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle (it stops the pool)
    if initializer is not None:
        initializer()


class WorkerPool(ProcessPoolExecutor):
    """A process pool that, left by an exception (Ctrl-C included), stops its workers at once
    instead of waiting for their running jobs; finished work stays where the jobs wrote it."""

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            return super().__exit__(exc_type, exc, tb)
        self.terminate()
        return False

    def terminate(self) -> None:
        """Cancel what has not started and end the worker processes now."""
        processes = list((getattr(self, "_processes", None) or {}).values())
        self.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            if process.is_alive():
                process.terminate()
        for process in processes:
            process.join(timeout=5)


def process_pool(workers: int, initializer: Callable[[], object] | None = None) -> WorkerPool:
    """``workers`` spawned processes (never forked: MuJoCo's EGL context and torch's threads do not
    survive a fork) that exit when this process dies, each running ``initializer`` (a module-level
    function) after :func:`exit_with_parent`."""
    from multiprocessing import get_context

    return WorkerPool(
        max_workers=workers,
        mp_context=get_context("spawn"),
        initializer=_init_worker,
        initargs=(initializer,),
    )

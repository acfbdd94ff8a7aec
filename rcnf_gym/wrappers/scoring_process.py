"""``ScoringProcess``: a detector in a process of its own, so scoring runs while the env steps.

Threads do not help here: robosuite's step is mostly Python and holds the GIL, and measured on the
book scene a scoring thread made a monitored step slower, not faster. A second process scores a
window in parallel with the next physics step and costs only the pipe's round trip
(``RCNFMonitorWrapper(..., asynchronous=True)`` uses it; ``benchmarks/monitor_overhead.py``
measures it). The process is started with ``spawn`` (safe with torch); a detector travels as its
checkpoint bytes (:meth:`~rcnf_gym.detectors.base.Detector.to_bytes`), any other object with a
``score(batch)`` method pickled. One window is in flight at a time.

>>> with ScoringProcess(detector) as scorer:  # doctest: +SKIP
...     scorer.submit(batch)
...     scores = scorer.result()
"""

from __future__ import annotations

import multiprocessing as mp
import pickle
from collections.abc import Mapping
from typing import Any

import numpy as np


def _serve(conn, payload: Any, as_bytes: bool, torch_threads: int) -> None:
    """The process's loop: score every batch received, send back ``("ok", scores)`` or ``("error", text)``."""
    from rcnf_gym._workers import exit_with_parent

    exit_with_parent()  # a killed parent takes the scoring process with it
    try:
        import torch

        torch.set_num_threads(torch_threads)
    except ImportError:  # a detector without torch
        pass
    if as_bytes:
        from rcnf_gym.detectors.base import from_bytes

        payload = from_bytes(payload)
    while True:
        batch = conn.recv()
        if batch is None:
            return
        try:
            conn.send(("ok", np.asarray(payload.score(batch), dtype=np.float64)))
        except Exception as e:  # reported in the caller's process
            conn.send(("error", f"{type(e).__name__}: {e}"))


class ScoringProcess:
    """A detector's ``score`` in a spawned process: :meth:`submit` a batch, :meth:`result` later.

    Args:
        detector: a :class:`~rcnf_gym.detectors.Detector` (sent as checkpoint bytes) or any
            picklable object with ``score(batch)``.
        torch_threads: torch threads in the scoring process (default 1: batch-1 windows gain
            nothing from more, and the env needs the other cores).
    """

    def __init__(self, detector: Any, torch_threads: int = 1) -> None:
        if not callable(getattr(detector, "score", None)):
            raise TypeError(f"detector {type(detector).__name__} has no score(batch) method")
        as_bytes = callable(getattr(detector, "to_bytes", None))
        payload = detector.to_bytes() if as_bytes else detector
        if mp.current_process().daemon:
            raise RuntimeError(
                "asynchronous scoring needs a process of its own, and this is a daemonic process "
                "(an AsyncVectorEnv or SubprocVecEnv worker); use SyncVectorEnv/DummyVecEnv, or "
                "VectorRCNFMonitor, which batches all sub-envs in one call"
            )
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._process = ctx.Process(
            target=_serve, args=(child, payload, as_bytes, int(torch_threads)), daemon=True
        )
        try:
            self._process.start()
        except (AttributeError, TypeError, pickle.PicklingError) as e:
            self._conn.close()
            raise TypeError(
                f"detector {type(detector).__name__} cannot be sent to the scoring process ({e}); "
                "give it to_bytes() (every rcnf-gym detector has it) or make it picklable"
            ) from e
        finally:
            child.close()
        self.pending = False

    def submit(self, batch: Mapping[str, Any]) -> None:
        """Send ``batch`` to be scored; the previous result must have been taken."""
        if self.pending:
            raise RuntimeError("a batch is already being scored: call result() first")
        self._conn.send(dict(batch))
        self.pending = True

    def result(self) -> np.ndarray:
        """The scores of the batch submitted last (waits for them)."""
        if not self.pending:
            raise RuntimeError("nothing submitted: call submit(batch) first")
        try:
            status, value = self._conn.recv()
        except EOFError:
            raise RuntimeError(
                f"the scoring process ended unexpectedly (exit code {self._process.exitcode})"
            ) from None
        finally:
            self.pending = False
        if status != "ok":
            raise RuntimeError(f"the scoring process failed: {value}")
        return value

    def score(self, batch: Mapping[str, Any]) -> np.ndarray:
        """Submit and wait: the same scores as ``detector.score(batch)``."""
        self.submit(batch)
        return self.result()

    def close(self) -> None:
        """Stop the process (idempotent)."""
        if self._process.is_alive():
            try:
                if self.pending:
                    self._conn.recv()
                self._conn.send(None)
            except (OSError, EOFError):
                pass
            self._process.join(timeout=5)
            if self._process.is_alive():
                self._process.terminate()
        self._conn.close()
        self.pending = False

    def __enter__(self) -> ScoringProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

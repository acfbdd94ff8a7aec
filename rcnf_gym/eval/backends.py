"""Where evaluation work runs: in this process, in local worker processes, or on a Ray cluster.

A backend maps a module-level function over work items and returns the results in item order,
whichever worker finished first. The evaluation hands it independent, reproducible units (chunks
of benchmark episodes to score, a task's live rollout jobs), so the results are the same on every
backend; only the wall clock changes.

- ``local`` with ``workers=1``: everything in this process, as without a backend.
- ``local`` with ``workers=N``: a pool of N spawned processes (one torch thread each), which exit
  when this process dies (:func:`~rcnf_gym._workers.exit_with_parent`).
- ``ray``: Ray tasks, ``ray.init(address=...)`` (``None``: Ray's default, the cluster ``ray start``
  started on this machine or else a new local instance; ``"auto"``: an existing cluster only;
  ``"host:6379"``, ``"ray://host:10001"``). ``workers`` caps the tasks in flight (default: the
  cluster's CPUs) and sizes a newly started local instance. Ray is imported only here, when used.

Every unit gets ``shared`` (e.g. the detectors' checkpoint bytes) and one item; Ray stores
``shared`` once in its object store, the local pool sends it with each item.

>>> with make_backend("local") as backend:
...     backend.map(_square_plus, [1, 2, 3], shared=10)
[11, 14, 19]
>>> make_backend("dask")
Traceback (most recent call last):
...
ValueError: backend='dask'; expected one of 'local', 'ray'
"""

from __future__ import annotations

import abc
import math
import os
import pickle
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any

BACKENDS = ("local", "ray")

RAY_ALTERNATIVE = "pip install ray==2.61.0, or use --backend local"

Unit = Callable[[Any, Any], Any]  # (shared, item) -> result, a module-level function
OnResult = Callable[[int, Any], None]  # (item index, result), called as results arrive


def _square_plus(shared: int, item: int) -> int:
    return item * item + shared


def one_thread() -> None:
    """Keep a worker to one CPU thread (OpenMP/MKL, and torch if loaded), so N workers use N cores."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != 1:
        torch.set_num_threads(1)


class Backend(abc.ABC):
    """Runs ``fn(shared, item)`` for every item; results in item order."""

    name: str = ""
    workers: int = 1

    @property
    def in_process(self) -> bool:
        """Whether work runs in this process (callers then skip shipping it anywhere)."""
        return False

    @abc.abstractmethod
    def map(
        self,
        fn: Unit,
        items: Sequence[Any],
        shared: Any = None,
        num_cpus: float = 1,
        on_result: OnResult | None = None,
    ) -> list[Any]:
        """``[fn(shared, item) for item in items]``, computed by the workers (``num_cpus`` each)."""

    def chunks(self, n: int, chunk_size: int | None = None) -> list[range]:
        """``range(n)`` cut into contiguous chunks: ``chunk_size`` each, by default about four per
        worker (load balance without much per-chunk overhead).

        >>> [list(r) for r in LocalBackend(2).chunks(5)]
        [[0], [1], [2], [3], [4]]
        >>> [list(r) for r in LocalBackend(1).chunks(5, chunk_size=2)]
        [[0, 1], [2, 3], [4]]
        """
        if chunk_size is None:
            chunk_size = max(1, math.ceil(n / (4 * max(1, self.workers))))
        if chunk_size < 1:
            raise ValueError(f"chunk_size={chunk_size}; expected at least 1")
        return [range(i, min(i + chunk_size, n)) for i in range(0, n, chunk_size)]

    def close(self) -> None:  # noqa: B027 (optional hook: nothing to release by default)
        """Release the workers."""

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(workers={self.workers})"


class LocalBackend(Backend):
    """This process (``workers=1``) or a pool of ``workers`` spawned processes, one thread each."""

    name = "local"

    def __init__(self, workers: int = 1) -> None:
        if not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers={workers!r}; expected an integer of at least 1")
        self.workers = workers
        self._pool = None

    @property
    def in_process(self) -> bool:
        return self.workers == 1

    def map(
        self,
        fn: Unit,
        items: Sequence[Any],
        shared: Any = None,
        num_cpus: float = 1,
        on_result: OnResult | None = None,
    ) -> list[Any]:
        if self.in_process:
            out = []
            for i, item in enumerate(items):
                out.append(fn(shared, item))
                if on_result is not None:
                    on_result(i, out[-1])
            return out
        from concurrent.futures import as_completed

        _check_picklable(shared)
        pool = self._executor()
        futures = {pool.submit(fn, shared, item): i for i, item in enumerate(items)}
        results: list[Any] = [None] * len(items)
        try:
            for future in as_completed(futures):
                i = futures[future]
                results[i] = future.result()
                if on_result is not None:
                    on_result(i, results[i])
        except BaseException as err:
            for future in futures:
                future.cancel()
            if isinstance(err, KeyboardInterrupt) and self._pool is not None:
                self._pool.terminate()  # Ctrl-C: do not wait for the running jobs
                self._pool = None
            raise
        return results

    def _executor(self):
        if self._pool is None:
            from rcnf_gym._workers import process_pool

            self._pool = process_pool(self.workers, initializer=one_thread)  # they exit with this process
        return self._pool

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def _check_picklable(shared: Any) -> None:
    try:
        pickle.dumps(shared)
    except Exception as err:
        raise ValueError(
            "local worker processes need picklable work (module-level functions and classes, not "
            f"lambdas or local functions): {type(err).__name__}: {err}; use --workers 1 or the ray "
            "backend (which pickles with cloudpickle)"
        ) from err


class RayBackend(Backend):
    """Ray tasks on a cluster; ``ray.init`` here unless Ray is already initialised in this process
    (then that instance is used and left running on :meth:`close`)."""

    name = "ray"

    def __init__(
        self, address: str | None = None, workers: int | None = None, init_kwargs: dict | None = None
    ) -> None:
        if workers is not None and (not isinstance(workers, int) or workers < 1):
            raise ValueError(f"workers={workers!r}; expected an integer of at least 1 (or None: all CPUs)")
        from rcnf_gym._optional import require

        ray = require("ray", extra="ray", what="the ray backend", alternative=RAY_ALTERNATIVE)
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            kwargs = {"include_dashboard": False, "log_to_driver": True, **(init_kwargs or {})}
            if workers is not None and address is None and "num_cpus" not in kwargs:
                kwargs["num_cpus"] = workers  # sizes a new local instance
            try:
                ray.init(address=address, **kwargs)
            except ValueError as err:  # found a running cluster: it has its own CPU count
                if "num_cpus" not in kwargs or "existing cluster" not in str(err):
                    raise
                kwargs.pop("num_cpus")
                ray.init(address=address, **kwargs)
            self._started = True
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.workers = workers or max(1, cpus)
        self._remotes: dict[tuple, Any] = {}

    def map(
        self,
        fn: Unit,
        items: Sequence[Any],
        shared: Any = None,
        num_cpus: float = 1,
        on_result: OnResult | None = None,
    ) -> list[Any]:
        ray = self._ray
        key = (fn, num_cpus)
        if key not in self._remotes:
            self._remotes[key] = ray.remote(num_cpus=num_cpus)(fn)
        remote = self._remotes[key]
        shared_ref = ray.put(shared)
        results: list[Any] = [None] * len(items)
        pending: dict[Any, int] = {}
        todo = iter(enumerate(items))
        try:
            while True:
                while len(pending) < self.workers:
                    nxt = next(todo, None)
                    if nxt is None:
                        break
                    pending[remote.remote(shared_ref, nxt[1])] = nxt[0]
                if not pending:
                    break
                done, _ = ray.wait(list(pending), num_returns=1)
                i = pending.pop(done[0])
                results[i] = ray.get(done[0])
                if on_result is not None:
                    on_result(i, results[i])
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
        return results

    def close(self) -> None:
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
        self._started = False

    def __repr__(self) -> str:
        return f"RayBackend(workers={self.workers})"


def ship_detectors(detectors: Mapping[str, Any]) -> dict[str, Any]:
    """What workers get of each detector: a :class:`~rcnf_gym.detectors.Detector` as its checkpoint
    bytes (weights, vocabulary, thresholds: what ``load`` reads), anything else pickled as it is;
    plus a key under which each worker process loads them once (:func:`worker_detectors`): the
    checkpoints' hash, so a worker that already holds the same detectors (a warm pool, a second
    evaluation) keeps them, their traced flows included; a fresh key for any other object."""
    import hashlib
    import uuid

    from rcnf_gym.detectors.base import Detector

    payloads = {
        name: ("checkpoint", d.to_bytes()) if isinstance(d, Detector) else ("object", d)
        for name, d in detectors.items()
    }
    digest = hashlib.sha1()
    for name, (how, value) in payloads.items():
        digest.update(repr(name).encode())
        digest.update(value if how == "checkpoint" else uuid.uuid4().bytes)
    return {"key": digest.hexdigest(), "detectors": payloads}


_WORKER_DETECTORS: dict[str, dict[str, Any]] = {}


def worker_detectors(shipped: Mapping[str, Any]) -> dict[str, Any]:
    """In a worker: the detectors of :func:`ship_detectors`, loaded once per process and shipment
    (only the latest shipment is kept), on one thread."""
    one_thread()
    key = shipped["key"]
    if key not in _WORKER_DETECTORS:
        from rcnf_gym.detectors.base import from_bytes

        _WORKER_DETECTORS.clear()
        _WORKER_DETECTORS[key] = {
            name: from_bytes(value) if how == "checkpoint" else value
            for name, (how, value) in shipped["detectors"].items()
        }
    one_thread()  # loading may have imported torch
    return _WORKER_DETECTORS[key]


def make_backend(
    name: str = "local", workers: int | None = None, address: str | None = None, **ray_init: Any
) -> Backend:
    """The backend called ``name``: ``"local"`` (``workers`` processes, default 1: this process) or
    ``"ray"`` (``address`` for ``ray.init``, ``workers`` tasks in flight, default all CPUs;
    ``ray_init``: more ``ray.init`` keywords, e.g. ``runtime_env``)."""
    if name not in BACKENDS:
        raise ValueError(f"backend={name!r}; expected one of {', '.join(map(repr, BACKENDS))}")
    if name == "local":
        if address is not None:
            raise ValueError(f"address={address!r} is for the ray backend; the local backend takes none")
        return LocalBackend(1 if workers is None else workers)
    return RayBackend(address=address, workers=workers, init_kwargs=ray_init)

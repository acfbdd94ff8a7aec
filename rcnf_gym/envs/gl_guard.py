"""A forked child must not create a MuJoCo EGL context once its parent made one: it deadlocks.

EGL (Mesa's llvmpipe here) keeps threads and locks that a ``fork()`` copies in whatever state they
were in, so the child's first EGL call can wait forever; that is what ``AsyncVectorEnv`` with its
default ``fork`` context does to a LIBERO scene (robosuite always builds an offscreen renderer).
Every env records the process that created its GL context (:func:`note_gl_context`) and checks,
before creating one (:func:`check_gl_context`), that it is not a forked copy of that process:
there it raises :class:`ForkedGLContextError`, which says to use ``context="spawn"``.

>>> note_gl_context()
>>> check_gl_context("LiberoEnv(task=5)")  # the same process: fine
"""

from __future__ import annotations

import os

from rcnf_gym.errors import UserError

_CREATOR_PID: int | None = None  # the process that created a GL context (inherited by a fork)


class ForkedGLContextError(UserError, RuntimeError):
    """An env made in a forked child of a process that holds a MuJoCo EGL context."""

    def __init__(self, what: str, parent: int) -> None:
        super().__init__(
            f"{what}: this process ({os.getpid()}) was forked from process {parent} after that one "
            "created a MuJoCo EGL context, and creating another here deadlocks in EGL. Start "
            "sub-processes with spawn (or forkserver) instead: "
            'gymnasium.vector.AsyncVectorEnv(env_fns, context="spawn") (or context="forkserver"), '
            'stable-baselines3 SubprocVecEnv(env_fns, start_method="spawn"), '
            'multiprocessing.get_context("spawn"); with the module-qualified id, e.g. '
            'gym.make("rcnf_gym:Libero10-v0", ...), so the spawned process finds it'
        )
        self.parent = parent


def _uses_egl() -> bool:
    return os.environ.get("MUJOCO_GL", "egl").lower() == "egl"


def note_gl_context() -> None:
    """Record that this process now holds a MuJoCo GL context (call it right after creating one)."""
    global _CREATOR_PID
    if _CREATOR_PID is None and _uses_egl():
        _CREATOR_PID = os.getpid()


def check_gl_context(what: str) -> None:
    """Raise :class:`ForkedGLContextError` (``what``: the env being made) if this process is a
    forked copy of one that created an EGL context; call it before creating a context."""
    if _CREATOR_PID is not None and _CREATOR_PID != os.getpid() and _uses_egl():
        raise ForkedGLContextError(what, _CREATOR_PID)

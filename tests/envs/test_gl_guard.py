"""A forked child of a process holding a MuJoCo EGL context fails fast with a clear error, where it
would otherwise deadlock in EGL: the guard itself, Fetch and a LIBERO scene under a fork-context
``AsyncVectorEnv``, each with a timeout so that a regression fails instead of hanging."""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
import threading
from functools import partial

import gymnasium as gym
import pytest

from rcnf_gym.envs.gl_guard import ForkedGLContextError
from rcnf_gym.errors import UserError

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")

GUARD = """
import multiprocessing, os
from rcnf_gym.envs.gl_guard import ForkedGLContextError, check_gl_context, note_gl_context

def check():
    check_gl_context("LiberoEnv(task=5)")

if __name__ == "__main__":
    note_gl_context()
    check()  # the creating process itself may make more
    spawned = multiprocessing.get_context("spawn").Process(target=check)
    spawned.start(); spawned.join(60)
    print("spawned", spawned.exitcode)
    pid = os.fork()
    if pid == 0:
        try:
            check()
        except ForkedGLContextError as err:
            print("forked:", err, flush=True)
            os._exit(3)
        os._exit(0)
    print("forked exit", os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]))
"""


def test_the_guard_refuses_a_forked_child_and_allows_spawn(tmp_path):
    script = tmp_path / "guard.py"
    script.write_text(GUARD)
    env = {**os.environ, "MUJOCO_GL": "egl"}
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "spawned 0" in out.stdout and "forked exit 3" in out.stdout
    assert 'context="spawn"' in out.stdout and "forkserver" in out.stdout and "deadlocks" in out.stdout


def test_the_error_is_a_user_error():
    err = ForkedGLContextError("LiberoEnv(task=5)", 1)
    assert isinstance(err, UserError) and isinstance(err, RuntimeError)
    assert str(err).startswith("LiberoEnv(task=5): this process")


def _async_fork_raises(make_child, capfd, timeout_s: float = 90.0) -> str:
    """Build a fork-context ``AsyncVectorEnv`` of one ``make_child`` env in a thread; it must raise
    within ``timeout_s`` (else its children are killed and the test fails). Returns the children's
    stderr."""
    result: dict[str, BaseException | None] = {}

    def build() -> None:
        try:
            envs = gym.vector.AsyncVectorEnv([make_child], context="fork")
            envs.close()
            result["error"] = None
        except BaseException as err:  # what the parent sees of a dead worker
            result["error"] = err

    thread = threading.Thread(target=build, daemon=True)
    thread.start()
    thread.join(timeout_s)
    hung = thread.is_alive()
    if hung:
        for child in multiprocessing.active_children():
            os.kill(child.pid, signal.SIGKILL)
        thread.join(30)
    stderr = capfd.readouterr().err
    assert not hung, "the forked child hung instead of raising"
    assert result["error"] is not None, "a forked child made an env under an inherited EGL context"
    return stderr


# a half-built AsyncVectorEnv complains in __del__ about its closed pipes: expected here
QUIET_DEL = pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")


@QUIET_DEL
def test_a_fork_context_async_vector_env_of_fetch_raises(capfd):
    from rcnf_gym.envs.fetch_env import FetchPickPlaceEnv

    parent = FetchPickPlaceEnv(include_rgb=True)
    try:
        parent.reset(seed=0)  # renders: this process now holds an EGL context
        stderr = _async_fork_raises(partial(FetchPickPlaceEnv, include_rgb=True), capfd)
    finally:
        parent.close()
    assert "ForkedGLContextError" in stderr and 'context="spawn"' in stderr


@QUIET_DEL
def test_a_fork_context_async_vector_env_of_a_libero_scene_raises(book_env, capfd):
    from rcnf_gym.envs.libero_env import LiberoEnv

    assert book_env.libero is not None  # a LIBERO scene (and its EGL context) in this process
    stderr = _async_fork_raises(partial(LiberoEnv, task=5), capfd)
    assert "ForkedGLContextError" in stderr and "LiberoEnv(task=" in stderr and "pick_up_the_book" in stderr
    assert 'AsyncVectorEnv(env_fns, context="spawn")' in stderr

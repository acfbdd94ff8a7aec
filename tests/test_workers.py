"""Worker processes exit when their parent is killed: the collection pool, the local evaluation
backend and the shared pool, each with two real spawned workers and a SIGKILLed parent."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
SUPPORT = ROOT / "tests" / "support"

PARENTS = {
    "pool": (
        "from rcnf_gym._workers import process_pool\n"
        "from worker_standins import pid_then_sleep\n"
        "pool = process_pool(2)\n"
        "futures = [pool.submit(pid_then_sleep, FOLDER) for _ in range(2)]\n"
        "futures[0].result()\n"
    ),
    "backend": (
        "from rcnf_gym.eval.backends import LocalBackend\n"
        "from worker_standins import pid_then_sleep\n"
        "LocalBackend(2).map(pid_then_sleep, [0, 1], shared=FOLDER)\n"
    ),
    "collect": (
        "import rcnf_gym.data.worker as worker\n"
        "from worker_standins import collect_one_standin\n"
        "from rcnf_gym.data.jobs import demo_jobs\n"
        "worker.collect_one = collect_one_standin\n"
        "worker.run_jobs(demo_jobs([5], 2), FOLDER, {}, workers=2)\n"
    ),
    "poll fallback": (
        "from rcnf_gym._workers import process_pool\n"
        "from worker_standins import pid_then_sleep_polling\n"
        "pool = process_pool(2)\n"
        "futures = [pool.submit(pid_then_sleep_polling, FOLDER) for _ in range(2)]\n"
        "futures[0].result()\n"
    ),
}


def _alive(pid: int) -> bool:
    """Running (a zombie left for init to reap has exited)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rpartition(")")[2].split()[0] not in ("Z", "X")


def _wait_for_two_workers(parent: subprocess.Popen, folder: Path) -> list[int]:
    """The process ids the two workers report in ``folder`` (each writes ``PID.pid`` when it starts)."""
    deadline = time.monotonic() + 120
    pids: list[int] = []
    while len(pids) < 2:
        assert time.monotonic() < deadline, "the two workers never started"
        assert parent.poll() is None, f"the parent ended early (status {parent.returncode})"
        time.sleep(0.1)
        pids = [int(p.stem) for p in folder.glob("*.pid")]
    return pids


def _still_alive_after(pids: list[int], seconds: float) -> list[int]:
    """Those of ``pids`` still running once ``seconds`` have passed (or as soon as none is)."""
    deadline = time.monotonic() + seconds
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    return [p for p in pids if _alive(p)]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("kind", list(PARENTS))
def test_workers_exit_when_their_parent_is_killed(tmp_path, kind):
    code = f"FOLDER = {str(tmp_path)!r}\n" + PARENTS[kind]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SUPPORT), str(ROOT)])}
    parent = subprocess.Popen([sys.executable, "-c", code], env=env, cwd=ROOT, stdin=subprocess.DEVNULL)
    pids: list[int] = []
    try:
        pids = _wait_for_two_workers(parent, tmp_path)
        assert parent.pid not in pids and all(_alive(p) for p in pids)
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=10)
        assert not _still_alive_after(pids, 10), "workers outlived their parent"
    finally:
        if parent.poll() is None:
            parent.kill()
        for pid in pids:  # never leave a stray worker behind, whatever failed
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl is Linux's")
def test_exit_with_parent_arms_the_kernel_signal():
    code = (
        "import ctypes, signal\n"
        "from rcnf_gym._workers import exit_with_parent\n"
        "assert exit_with_parent() == 'prctl'\n"
        "sig = ctypes.c_int()\n"
        "ctypes.CDLL(None).prctl(2, ctypes.byref(sig), 0, 0, 0)  # PR_GET_PDEATHSIG\n"
        "print(sig.value)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert int(out.stdout) == signal.SIGTERM


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("to", ["group", "parent"])
@pytest.mark.parametrize("kind", ["backend", "collect"])
def test_ctrl_c_stops_the_workers_at_once_and_quietly(tmp_path, kind, to):
    """SIGINT to the whole process group (a terminal's Ctrl-C) or to the parent alone (``kill -INT``)
    ends the parent within seconds although the workers' jobs would run two more minutes, and no
    worker prints a traceback."""
    body = "\n".join("    " + line for line in PARENTS[kind].splitlines())
    code = (
        f"FOLDER = {str(tmp_path)!r}\nimport signal, sys\n"
        # as in a terminal: a background job (nohup, &) inherits SIGINT ignored
        "signal.signal(signal.SIGINT, signal.default_int_handler)\ntry:\n"
        f"{body}\n"
        "except KeyboardInterrupt:\n    print('interrupted', file=sys.stderr)\n    sys.exit(130)\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SUPPORT), str(ROOT)])}
    parent = subprocess.Popen(
        [sys.executable, "-c", code], env=env, cwd=ROOT, stdin=subprocess.DEVNULL,
        stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    pids: list[int] = []
    try:
        pids = _wait_for_two_workers(parent, tmp_path)
        start = time.monotonic()
        (os.killpg if to == "group" else os.kill)(parent.pid, signal.SIGINT)
        _, stderr = parent.communicate(timeout=30)
        assert parent.returncode == 130 and time.monotonic() - start < 15, (parent.returncode, stderr)
        assert "Traceback" not in stderr, stderr
        assert not _still_alive_after(pids, 10), "workers outlived the interrupt"
    finally:
        if parent.poll() is None:
            parent.kill()
        for pid in pids:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)

"""Child processes of the tests: installed executables, helper processes with a ``ready`` handshake, group stops.

A helper process runs in a session (process group) of its own with its output in a log file, so a test can
stop it with everything it started, and a failure shows what the process said.
"""
from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path

import pytest
from mavts_bringup.node_processes import find_executable, stop_group

READY_LINE = "ready"
"""What a helper process prints (a line of its own) once it is up: busy_publisher, record_writer, the talkers."""
READY_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 10.0
LOG_TAIL_CHARS = 3000


def find_installed(env: Mapping[str, str], package: str, executable: str) -> Path | None:
    """``lib/<package>/<executable>`` in the first AMENT_PREFIX_PATH prefix that has it, as ``ros2 run`` finds it."""
    return find_executable(env, package, executable)


def installed_executable(env: Mapping[str, str], package: str, executable: str) -> str:
    """Like :func:`find_installed`, but a missing executable fails the test, saying how to install it."""
    found = find_installed(env, package, executable)
    if found is None:
        raise AssertionError(f"{package}/{executable} is not installed under AMENT_PREFIX_PATH "
                             "(run scripts/mavts setup)")
    return str(found)


def log_tail(path: Path, chars: int = LOG_TAIL_CHARS) -> str:
    """The last ``chars`` characters of a log file (empty when it does not exist yet)."""
    return path.read_text(errors="replace")[-chars:] if path.exists() else ""


def group_alive(pgid: int) -> bool:
    """True while the process group ``pgid`` has a member."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def stop_process_group(process: subprocess.Popen) -> None:
    """SIGINT the process's group (started in a session of its own), then SIGKILL it if it lingers."""
    stop_group(process, STOP_TIMEOUT_S)


def interrupt(process: subprocess.Popen, timeout_s: float = STOP_TIMEOUT_S) -> int:
    """Ctrl-C the process's group and return its exit status once it has stopped."""
    os.killpg(process.pid, signal.SIGINT)
    return process.wait(timeout=timeout_s)


def start_logged(command: Sequence[str], env: Mapping[str, str], log_path: Path) -> subprocess.Popen:
    """Start ``command`` in a session of its own, stdout and stderr into ``log_path``."""
    with open(log_path, "w", encoding="utf-8") as log:
        return subprocess.Popen(list(command), env=dict(env), stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)


def wait_until_ready(process: subprocess.Popen, log_path: Path, timeout_s: float = READY_TIMEOUT_S) -> None:
    """Return once the process printed :data:`READY_LINE`; stop it and fail the test if it exits or times out."""
    deadline = time.monotonic() + timeout_s
    while READY_LINE not in log_path.read_text(errors="replace").splitlines():
        if process.poll() is not None or time.monotonic() > deadline:
            stop_process_group(process)
            pytest.fail(f"{process.args[:2]} did not get ready (exit {process.returncode}):\n{log_tail(log_path)}")
        time.sleep(0.05)


@contextmanager
def logged_process(command: Sequence[str], env: Mapping[str, str], log_path: Path,
                   ready: bool = False) -> Iterator[subprocess.Popen]:
    """Run ``command`` (:func:`start_logged`) for the ``with`` block, its group stopped at the end.

    With ``ready`` the block starts only once the process printed :data:`READY_LINE`.
    """
    process = start_logged(command, env, log_path)
    try:
        if ready:
            wait_until_ready(process, log_path)
        yield process
    finally:
        stop_process_group(process)

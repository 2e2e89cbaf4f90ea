"""Child processes of the tests: installed executables, helper processes with a ``ready`` handshake, group stops.

A helper process runs in a session (process group) of its own with its output in a log file, so a test can
stop it with everything it started, and a failure shows what the process said.
"""
from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path

import pytest
from mavts_bringup import node_processes
from mavts_bringup.node_processes import stop_group

READY_LINE = "ready"
"""What a helper process prints (a line of its own) once it is up: busy_publisher, record_writer, the talkers."""
READY_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 10.0
LOG_TAIL_CHARS = 3000
POLL_S = 0.05


def installed_executable(env: Mapping[str, str], package: str, executable: str) -> str:
    """The product's :func:`~mavts_bringup.node_processes.installed_executable`; a missing one fails the test."""
    try:
        return node_processes.installed_executable(env, package, executable)
    except FileNotFoundError as missing:
        raise AssertionError(str(missing)) from None


def wait_for(predicate: Callable[[], object], timeout_s: float, what: str,
             process: subprocess.Popen | None = None, log_path: Path | None = None) -> None:
    """Return once ``predicate()`` is true; fail the test after ``timeout_s`` or when ``process`` exits first.

    ``what`` names the awaited condition in the failure, followed by the tail of ``log_path``.
    """
    deadline = time.monotonic() + timeout_s
    while not predicate():
        exited = process is not None and process.poll() is not None
        if exited or time.monotonic() > deadline:
            reason = f"exited with {process.returncode}" if exited else f"not within {timeout_s} s"
            tail = f":\n{log_tail(log_path)}" if log_path is not None else ""
            pytest.fail(f"waiting for {what}: {reason}{tail}")
        time.sleep(POLL_S)


def log_lines(path: Path) -> list[str]:
    """The lines of a log file so far (empty when it does not exist yet)."""
    return path.read_text(errors="replace").splitlines() if path.exists() else []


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


def wait_for_line(process: subprocess.Popen, log_path: Path, line: str, timeout_s: float = READY_TIMEOUT_S) -> None:
    """Return once the process printed ``line`` (a line of its own); fail the test if it exits or times out."""
    wait_for(lambda: line in log_lines(log_path), timeout_s, f"{process.args[:2]} to print {line!r}",
             process, log_path)


def wait_until_ready(process: subprocess.Popen, log_path: Path, timeout_s: float = READY_TIMEOUT_S) -> None:
    """Return once the process printed :data:`READY_LINE`; fail the test if it exits or times out."""
    wait_for_line(process, log_path, READY_LINE, timeout_s)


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

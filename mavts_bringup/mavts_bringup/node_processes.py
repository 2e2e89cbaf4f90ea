"""Node processes as ``ros2 run`` starts them, without ROS: finding an executable, the child environment, stopping
a process group. Shared by the HIL orchestrator (``hil_cli``), the fault harness and the tests.
"""
from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import IO

STOP_TIMEOUT_S = 10.0
DOMAIN_IDS = range(1, 101)
"""The ROS_DOMAIN_IDs a run picks from when the caller sets none (all valid with DDS's default ports)."""
_held_domain: dict[Path, tuple[int, IO[str]]] = {}  # lock folder -> (domain, its open lock file), for the process' life


def find_executable(env: Mapping[str, str], package: str, executable: str) -> Path | None:
    """``lib/<package>/<executable>`` in the first AMENT_PREFIX_PATH prefix that has it (as ``ros2 run``), or None."""
    for prefix in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        candidate = Path(prefix) / "lib" / package / executable
        if prefix and candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    return None


def installed_executable(env: Mapping[str, str], package: str, executable: str) -> str:
    """:func:`find_executable`, or FileNotFoundError saying how to install it."""
    found = find_executable(env, package, executable)
    if found is None:
        raise FileNotFoundError(f"{package}/{executable} is not installed under AMENT_PREFIX_PATH "
                                "(run scripts/mavts setup, or source scripts/activate)")
    return str(found)


def claim_domain_id(lock_dir: Path | None = None, ids: range = DOMAIN_IDS) -> int:
    """The caller's ROS_DOMAIN_ID when set; else a domain of ``ids`` that no other process on this host holds.

    Two runs on one host must not share a domain: their nodes would exchange topics. A domain is held by an
    exclusive ``flock`` on ``<lock_dir>/mavts-ros-domain-<id>.lock`` (default: the system's temporary folder)
    for the rest of this process's life; the kernel releases it when the process ends, also on SIGKILL. The
    search starts at an offset spread by pid; a second call in the same process returns the same domain.
    RuntimeError naming the range when every domain is held.
    """
    value = os.environ.get("ROS_DOMAIN_ID", "")
    if value.isdigit():
        return int(value)
    folder = Path(lock_dir or tempfile.gettempdir())
    if folder in _held_domain:
        return _held_domain[folder][0]
    for k in range(len(ids)):
        candidate = ids[(os.getpid() + k) % len(ids)]
        lock = open(folder / f"mavts-ros-domain-{candidate}.lock", "w", encoding="utf-8")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.close()
            continue
        _held_domain[folder] = (candidate, lock)
        return candidate
    raise RuntimeError(f"every ROS_DOMAIN_ID in [{ids[0]}, {ids[-1]}] is held by another run on this host "
                       f"(locks in {folder}); set ROS_DOMAIN_ID to choose one")


def child_environment(domain_id: int) -> dict[str, str]:
    """This process's environment for a node: its ROS_DOMAIN_ID, DDS on loopback unless the user says otherwise."""
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    return env


def stop_group(process: subprocess.Popen, timeout_s: float = STOP_TIMEOUT_S) -> None:
    """SIGCONT (an injection may have left it stopped) and SIGINT the process's group, SIGKILL what lingers."""
    for sig in (signal.SIGCONT, signal.SIGINT):
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:
            return
    try:
        process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=timeout_s)

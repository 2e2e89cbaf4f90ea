"""Node processes as ``ros2 run`` starts them, without ROS: finding an executable, the child environment, stopping
a process group. Shared by the HIL orchestrator (``hil_cli``), the fault harness and the tests.
"""
from __future__ import annotations

import os
import signal
import subprocess
from collections.abc import Mapping
from pathlib import Path

STOP_TIMEOUT_S = 10.0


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

"""Helpers for node-level tests: a node under test in its own process, a test client in-process.

The client gets its own rclpy Context bound to the same private ROS_DOMAIN_ID
as the process under test, so tests never see each other's traffic, and
discovery stays on loopback (conftest sets ROS_AUTOMATIC_DISCOVERY_RANGE).

Importing this module fails the importing test module where rclpy is missing
(pytest outside ``scripts/mavts test``), naming the reason; import it before any other ROS module.
"""
from __future__ import annotations

import subprocess
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import NamedTuple

try:
    import rclpy
except ImportError as missing:
    raise ImportError(f"{missing}: rclpy comes with the ROS environment; run the tests with scripts/mavts test") \
        from missing

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
# One client and one spin loop for the tests and the fault harness.
from mavts_bringup.faults.hil_support import client_node, spin_until  # noqa: E402,F401
from support.processes import installed_executable, log_tail, logged_process  # noqa: E402


def ros_args(namespace: str | None = None, parameters: Mapping[str, str] | None = None) -> list[str]:
    """``--ros-args`` with a namespace remapping and ``-p name:=value`` for each parameter."""
    args = ["--ros-args"]
    if namespace is not None:
        args += ["-r", f"__ns:={namespace}"]
    for name, value in (parameters or {}).items():
        args += ["-p", f"{name}:={value}"]
    return args


class RunningNode(NamedTuple):
    """An installed executable running as a process, and the test's client node that talks to it."""

    process: subprocess.Popen
    log: Path
    node: Node
    executor: SingleThreadedExecutor

    def log_tail(self) -> str:
        """The end of the process's output, for assertion messages."""
        return log_tail(self.log)


@contextmanager
def node_under_test(ros_env: dict[str, str], tmp_path: Path, package: str, executable: str, namespace: str,
                    parameters: Mapping[str, str] | None = None) -> Iterator[RunningNode]:
    """Run ``ros2 run package executable`` in ``namespace`` with a client node on the same private domain.

    The process's output goes to ``tmp_path/<executable>.log``; it is stopped (SIGINT, then SIGKILL) on exit.
    """
    command = [installed_executable(ros_env, package, executable), *ros_args(namespace, parameters)]
    log = tmp_path / f"{executable}.log"
    with logged_process(command, ros_env, log) as process, \
            client_node(f"{executable}_test_client", int(ros_env["ROS_DOMAIN_ID"])) as (node, executor):
        yield RunningNode(process, log, node, executor)

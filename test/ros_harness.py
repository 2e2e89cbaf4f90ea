"""Helpers for node-level tests: a node under test in its own process, a test client in-process.

The client gets its own rclpy Context bound to the same private ROS_DOMAIN_ID
as the process under test, so tests never see each other's traffic, and
discovery stays on loopback (conftest sets ROS_AUTOMATIC_DISCOVERY_RANGE).
"""
from __future__ import annotations

import os
import signal
import subprocess
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

STOP_TIMEOUT_S = 10.0


def installed_executable(env: dict[str, str], package: str, executable: str) -> str:
    """Path of ``lib/<package>/<executable>`` over AMENT_PREFIX_PATH, as ``ros2 run`` finds it."""
    for prefix in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        candidate = Path(prefix) / "lib" / package / executable
        if prefix and candidate.is_file() and os.access(candidate, os.X_OK):
            return str(candidate)
    raise AssertionError(f"{package}/{executable} is not installed under AMENT_PREFIX_PATH (run scripts/mavts setup)")


def stop_process_group(process: subprocess.Popen) -> None:
    """SIGINT the process's group (started with ``start_new_session``), then SIGKILL it if it lingers."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGINT)
        try:
            process.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=STOP_TIMEOUT_S)


@contextmanager
def node_process(command: list[str], env: dict[str, str], log_path: Path) -> Iterator[subprocess.Popen]:
    """Start ``command`` (a node) with its output in ``log_path``; SIGINT then kill on exit."""
    with open(log_path, "w", encoding="utf-8") as log:
        process = subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            yield process
        finally:
            stop_process_group(process)


@contextmanager
def client_node(name: str, domain_id: int) -> Iterator[tuple[Node, SingleThreadedExecutor]]:
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node(name, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def spin_until(executor: SingleThreadedExecutor, done: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if done():
            return True
        executor.spin_once(timeout_sec=0.05)
    return done()

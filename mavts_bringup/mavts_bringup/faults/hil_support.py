"""What the node, link and operator rows share: a private ROS domain, node processes, a client node.

The rows inject from outside the code under test: signals to process groups, restarts of an executable,
an rclpy publisher of their own. This module gives them the pieces: the environment of a child process
(loopback-only DDS, the row's ROS_DOMAIN_ID), an installed executable started in its own process group with
its log in the row's directory, and an in-process client node on its own rclpy Context.
"""
from __future__ import annotations

import json
import subprocess
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

import rclpy
from mavts_bringup.node_processes import child_environment, installed_executable, stop_group
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node


def child_env(domain: int) -> dict[str, str]:
    return child_environment(domain)


def executable(package: str, name: str, env: dict[str, str]) -> str:
    return installed_executable(env, package, name)


@contextmanager
def node_process(command: list[str], env: dict[str, str], log_path: Path) -> Iterator[subprocess.Popen]:
    """``command`` in its own process group, output in ``log_path``; stopped on exit."""
    with open(log_path, "w", encoding="utf-8") as log:
        process = subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT,
                                   stdin=subprocess.DEVNULL, start_new_session=True)
        try:
            yield process
        finally:
            stop_group(process)


@contextmanager
def client_node(name: str, domain: int) -> Iterator[tuple[Node, SingleThreadedExecutor]]:
    """An rclpy node with its own Context and executor on ``domain`` (a test's or the harness's), shut down on exit."""
    context = Context()
    rclpy.init(context=context, domain_id=domain)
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
    """Spin until ``done()`` is true or ``timeout_s`` [s] has passed; the last ``done()``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if done():
            return True
        executor.spin_once(timeout_sec=0.01)
    return done()


def spin_for(executor: SingleThreadedExecutor, duration_s: float, each: Callable[[], None] | None = None) -> None:
    """Spin for ``duration_s``, calling ``each`` between callbacks (e.g. a stand-in's publisher)."""
    deadline = time.monotonic() + duration_s
    while time.monotonic() < deadline:
        if each is not None:
            each()
        executor.spin_once(timeout_sec=0.01)


def rss_kib(pid: int) -> int:
    """Resident set size of ``pid`` [KiB] from /proc (0 when gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def fmt(value: float | None) -> str:
    """A measured time or distance for a row's detail line ('-' when not seen)."""
    return "-" if value is None else f"{value:.3f}"


def conclude(out_dir: Path, record: dict, failures: list[str], detail: str) -> str:
    """Write ``observations.json`` (every measurement and bound of the row); the detail with the failures first."""
    record["failures"] = failures
    (out_dir / "observations.json").write_text(json.dumps(record, indent=2, default=str) + "\n")
    return "; ".join(failures) + " | " + detail if failures else detail

"""The executor every MAVTS executable spins its nodes in.

rclpy's ``EventsExecutor`` (``rclpy.experimental``, Jazzy) by default: middleware events
(a message, a service request, a timer expiry) are queued by C++ callbacks and dispatched one by
one, without the ``SingleThreadedExecutor``'s rebuild of a wait set in Python on every
iteration. On the HIL graph (``bench hil``, prototype_3quad, 2-core machine) the busiest node
takes about a third less CPU with it, and without real-time priority the control path's jitter
and latency fall by about a third; the figures of both executors are in ``docs/results.md``.

It is driven by a loop of ``spin_once(timeout_sec=SPIN_SLICE_S)``, never by its ``spin()``: in
rclpy 7.1 ``spin()`` keeps running after the context is shut down (Ctrl-C and SIGTERM no longer
stop the process) and holds the GIL throughout, so the controller's other Python threads never
run. ``spin_once`` releases the GIL while it waits, and between calls the loop sees a shut-down
context within ``SPIN_SLICE_S``.

``MAVTS_EXECUTOR=single_threaded`` selects rclpy's ``SingleThreadedExecutor`` instead (for an
rclpy without the experimental executor, or to compare the two); any other value is refused.
The names import no rclpy (rclpy is imported when an executor is made), so ROS-free tools such
as ``bench hil`` use them.
"""
from __future__ import annotations

import os
from typing import Any, Callable

ENV_VARIABLE = "MAVTS_EXECUTOR"
EXECUTORS = ("events", "single_threaded")
DEFAULT_EXECUTOR = "events"
# Longest wait inside one spin_once [s]: bounds how late a shut-down context is noticed.
SPIN_SLICE_S = 0.1


def executor_kind() -> str:
    """The executor ``MAVTS_EXECUTOR`` names (default ``events``); ValueError naming the variable."""
    kind = os.environ.get(ENV_VARIABLE, DEFAULT_EXECUTOR) or DEFAULT_EXECUTOR
    if kind not in EXECUTORS:
        raise ValueError(f"{ENV_VARIABLE}={kind!r} must be one of {', '.join(EXECUTORS)}")
    return kind


def make_executor(kind: str) -> tuple[Any, Callable[[], None]]:
    """An executor of ``kind`` and the function that spins it until the context is shut down."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    if kind == "single_threaded":
        executor = SingleThreadedExecutor()
        return executor, executor.spin
    from rclpy.experimental import EventsExecutor
    executor = EventsExecutor()

    def spin() -> None:
        while rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_SLICE_S)
    return executor, spin

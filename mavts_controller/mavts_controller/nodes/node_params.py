"""Node plumbing shared by every MAVTS node: parameters and QoS profiles.

Each node declares its parameters once, from a table of :class:`ParamSpec`
(name, default, unit, description, range), and gets back a plain dict of
validated values to freeze into its core's settings dataclass. A value out
of range at start-up is refused with the parameter's name, value and bound
(:class:`ParameterError`); the node's ``main`` turns it into exit code 2.

A parameter whose spec says ``runtime=True`` can also be changed on the
running node (``ros2 param set``): :func:`accept_runtime_changes` checks the
new values with the same ranges, hands them to the node to apply, and answers
the request with the reason when it refuses; the node keeps its old value
then. Every other parameter is refused as start-up only, since the node read
it once into a core it does not rebuild.
"""
from __future__ import annotations

import math
import signal
import threading
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mavts_controller.nodes.executor import executor_kind, make_executor

# Control data: the newest sample matters, a late one is worthless, so no
# retransmission backlog (best effort, depth 1 on the subscriber side too).
CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
# Commands and references must arrive: reliable; a late joiner gets the last one.
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Diagnostics and logs for people and recorders: reliable, a short queue.
DIAGNOSTIC_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                            reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# Operator inputs (goal, joystick): reliable, a few in flight.
OPERATOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                          reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


class ParameterError(ValueError):
    """A node parameter is out of its range or of the wrong type."""


@dataclass(frozen=True)
class ParamSpec:
    """One node parameter: default, unit, meaning and admissible range.

    ``low``/``high`` bound numbers (inclusive); ``choices`` bounds strings.
    ``runtime``: the running node applies a new value (else start-up only).
    """

    name: str
    default: Any
    unit: str
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    runtime: bool = False

    def descriptor(self) -> ParameterDescriptor:
        text = f"{self.description} [{self.unit}]" if self.unit else self.description
        if self.choices:
            text += f" (one of: {', '.join(self.choices)})"
        text += "; can change at run time" if self.runtime else "; start-up only"
        descriptor = ParameterDescriptor(name=self.name, description=text)
        # rclpy ranges need both ends and a step; they show in `ros2 param describe`.
        if isinstance(self.default, bool) or self.low is None or self.high is None:
            return descriptor
        if isinstance(self.default, int):
            descriptor.integer_range = [IntegerRange(from_value=int(self.low), to_value=int(self.high), step=0)]
        elif isinstance(self.default, float):
            descriptor.floating_point_range = [FloatingPointRange(from_value=float(self.low),
                                                                  to_value=float(self.high), step=0.0)]
        return descriptor

    def check(self, value: Any) -> Any:
        if self.choices and value not in self.choices:
            raise ParameterError(f"parameter '{self.name}' = {value!r} is not one of {self.choices}")
        values = value if isinstance(value, (list, tuple)) else [value]
        for item in values:
            if isinstance(item, (int, float)) and not isinstance(item, bool):
                if not math.isfinite(float(item)):
                    raise ParameterError(f"parameter '{self.name}' = {value!r} must be finite")
                if self.low is not None and item < self.low:
                    raise ParameterError(f"parameter '{self.name}' = {value!r} is below its bound {self.low} {self.unit}")
                if self.high is not None and item > self.high:
                    raise ParameterError(f"parameter '{self.name}' = {value!r} is above its bound {self.high} {self.unit}")
        return value


def declare_parameters(node: Node, specs: Sequence[ParamSpec],
                       apply: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Declare every parameter once and return their validated values by name.

    Later set requests go through :func:`accept_runtime_changes` with ``apply``
    (needed when any spec is ``runtime``), so no parameter changes on the
    running node without being checked and applied.
    """
    values: dict[str, Any] = {}
    for spec in specs:
        try:
            parameter = node.declare_parameter(spec.name, spec.default, spec.descriptor())
        except Exception as error:  # rclpy raises its own types for range/type failures
            raise ParameterError(f"parameter '{spec.name}': {error}") from error
        values[spec.name] = spec.check(parameter.value)
    accept_runtime_changes(node, specs, apply)
    return values


STARTUP_ONLY = "start-up only"
"""The reason a set request for a parameter without ``runtime`` gets (with the name and what to do)."""


def accept_runtime_changes(node: Node, specs: Sequence[ParamSpec],
                           apply: Callable[[dict[str, Any]], None] | None = None) -> None:
    """Answer parameter set requests on ``node``: check, then apply or refuse with the reason.

    A request is taken whole or not at all. It is refused when it names a
    parameter of ``specs`` that is not ``runtime`` (start-up only) or a value
    outside its range (the bound is named). Otherwise ``apply`` gets the new
    values by name; it checks what one value cannot show (two parameters that
    must agree) and raises :class:`ParameterError` to refuse, before it
    changes anything. Parameters outside ``specs`` (rclpy's own, such as
    ``use_sim_time``) are left to rclpy.
    """
    by_name = {spec.name: spec for spec in specs}
    if apply is None and any(spec.runtime for spec in specs):
        raise ValueError("run-time parameters need an apply function")

    def refuse(reason: str) -> SetParametersResult:
        node.get_logger().warning(f"parameter change refused: {reason}")
        return SetParametersResult(successful=False, reason=reason)

    def on_set(parameters: list[Parameter]) -> SetParametersResult:
        changes: dict[str, Any] = {}
        for parameter in parameters:
            spec = by_name.get(parameter.name)
            if spec is None:
                continue
            if not spec.runtime:
                return refuse(f"parameter '{spec.name}' is {STARTUP_ONLY}: restart the node to change it")
            try:
                changes[spec.name] = spec.check(parameter.value)
            except ParameterError as error:
                return refuse(str(error))
        if changes and apply is not None:
            try:
                apply(changes)
            except ParameterError as error:
                return refuse(str(error))
            node.get_logger().info(f"parameters changed: {changes}")
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)


def parameter_table_markdown(specs: Sequence[ParamSpec]) -> str:
    """The parameter table of one node (docs/nodes.md)."""
    rows = ["| parameter | default | unit | range | changes | meaning |", "| --- | --- | --- | --- | --- | --- |"]
    for spec in specs:
        bound = ", ".join(spec.choices) if spec.choices else (
            f"[{spec.low}, {spec.high}]" if spec.low is not None or spec.high is not None else "")
        when = "run time" if spec.runtime else STARTUP_ONLY
        rows.append(f"| `{spec.name}` | `{spec.default!r}` | {spec.unit} | {bound} | {when} | {spec.description} |")
    return "\n".join(rows)


def spin_until_stopped(spin: Callable[[], Any], logger: Any, context: Context | None = None) -> bool:
    """Run ``spin``; True when it ended because the process was told to stop.

    rclpy's signal handler shuts the context down on SIGINT/SIGTERM from its
    own thread, while the main thread may be inside a callback: that
    callback's next ``publish`` then raises ``RCLError: publisher's context
    is invalid``. Such an error after the context is gone is the stop itself,
    not a fault, so the process still exits 0. An error while the context is
    alive is a real fault and propagates (exit 1).
    """
    try:
        spin()
        return False
    except (KeyboardInterrupt, ExternalShutdownException):
        return True
    except Exception as error:  # noqa: BLE001 - re-raised unless the context is already shut down
        if rclpy.ok(context=context):
            raise
        logger.info(f"stopped during a callback ({type(error).__name__}: {error})")
        return True


def let_callbacks_finish_on_ctrl_c() -> None:
    """Make a first Ctrl-C stop the executor between callbacks, not inside one.

    Call before ``rclpy.init``. rclpy's C signal handler shuts the context
    down (which stops ``spin``) and then chains to Python's, which by default
    raises KeyboardInterrupt wherever the main thread is: halfway through a
    callback's file write, for instance (inside mcap's ``add_message`` it
    leaves the recorder's file unreadable; one HIL run lost its metrics so). Python's handler becomes this one: the
    first SIGINT does nothing more than rclpy's shutdown, so the running
    callback completes; a second SIGINT raises KeyboardInterrupt, for a
    callback that never returns. SIGTERM is not chained by rclpy and needs
    nothing. No effect outside the main thread (signals are handled there only).
    """
    if threading.current_thread() is not threading.main_thread():
        return
    received = {"count": 0}

    def on_sigint(_signum: int, _frame: Any) -> None:
        received["count"] += 1
        if received["count"] > 1:
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_sigint)


def run_nodes(node_factories: Sequence[Callable[[], Node]], name: str, args: list[str] | None = None) -> int:
    """The ``main`` of every MAVTS executable: build the nodes, spin them in one executor.

    The executor is :mod:`mavts_controller.nodes.executor`'s (``MAVTS_EXECUTOR``).

    Returns 0 after a clean shutdown (Ctrl-C or an external shutdown) and 2
    when a node refuses its parameters (the message names the parameter) or
    ``MAVTS_EXECUTOR`` names no executor.
    """
    try:
        kind = executor_kind()
    except ValueError as error:
        rclpy.logging.get_logger(name).fatal(str(error))
        return 2
    let_callbacks_finish_on_ctrl_c()
    rclpy.init(args=args)
    nodes: list[Node] = []
    try:
        for factory in node_factories:
            nodes.append(factory())
    except ParameterError as error:
        rclpy.logging.get_logger(name).fatal(f"bad parameter: {error}")
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        return 2
    executor, spin = make_executor(kind)
    for node in nodes:
        executor.add_node(node)
    try:
        spin_until_stopped(spin, nodes[0].get_logger())
    finally:
        # Release the executor's guard conditions before the context goes
        # (see mavts_ros2_fallback.graph.cli_node: otherwise __del__ may raise).
        executor.shutdown(timeout_sec=0.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0

"""The CLI's own short-lived node and ROS graph queries.

rclpy is imported here only, lazily, so ``ros2 run`` and ``ros2 interface``
never pay for it. The node's name starts with an underscore, which makes it
hidden: ``ros2 node list`` does not show it, as with ros2cli's own node.

Signals: rclpy is initialised without its signal handlers, and a first Ctrl-C
is only noted: :func:`spin_for` raises ``KeyboardInterrupt`` itself once the
running ``spin_once`` has returned, so the interrupt never lands inside
rclpy's executor (where it can leave the executor or the node unable to shut
down); the commands turn it into a clean exit. A second Ctrl-C raises at once,
for a command stuck elsewhere.
"""
from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

# Discovery on loopback normally completes in a few hundred ms; a lone CLI
# node gives the graph this long before answering "list"-type questions.
DEFAULT_SPIN_TIME_S = 1.0
# Longest wait for a publisher of a topic whose type must come from the graph.
DEFAULT_TYPE_WAIT_S = 5.0
# After the initial spin the graph must stay unchanged this long to count as
# discovered; Fast DDS reports endpoints (topics) some time after participants
# (nodes), more so on a loaded machine.
SETTLE_S = 0.3
# Longest extra wait beyond the initial spin for the graph to settle.
MAX_SETTLE_EXTRA_S = 3.0
# Longest blocking wait inside one spin_once: bounds the Ctrl-C latency.
SPIN_SLICE_S = 0.05
HIDDEN_PREFIX = "_"
_INTERRUPTS = {"count": 0}  # Ctrl-Cs seen while a cli_node is up (main thread only)


def _note_interrupt(_signum: int, _frame: Any) -> None:
    _INTERRUPTS["count"] += 1
    if _INTERRUPTS["count"] > 1:
        raise KeyboardInterrupt


@contextlib.contextmanager
def _deferred_ctrl_c() -> Iterator[None]:
    """SIGINT noted for :func:`spin_for` while inside; the previous handler back on exit."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _INTERRUPTS["count"] = 0
    previous = signal.signal(signal.SIGINT, _note_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def cli_node(purpose: str) -> Iterator[Any]:
    """An initialised rclpy context with one hidden node, torn down on exit.

    Parameters
    ----------
    purpose
        Short word put in the node name (``_ros2cli_fallback_<purpose>_<pid>``).
    """
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    executor = None
    with _deferred_ctrl_c():
        try:
            node = rclpy.create_node(f"{HIDDEN_PREFIX}ros2cli_fallback_{purpose}_{os.getpid()}",
                                     context=context, start_parameter_services=False)
            # One executor for the node's life (node.executor is a weak
            # reference; this name keeps it alive), shut down explicitly below.
            # Without shutdown(), an executor interrupted by Ctrl-C lives on in
            # the traceback until interpreter exit; its SIGINT guard condition
            # may then be finalised first, and Executor.__del__ destroys it a
            # second time: rclpy prints an InvalidHandle traceback.
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            yield node
        finally:
            if executor is not None:
                executor.shutdown(timeout_sec=0.0)
            if node is not None:
                node.destroy_node()
            context.try_shutdown()


def spin_for(node: Any, duration_s: float,
             until: Callable[[], bool] | None = None) -> bool:
    """Spin ``node`` for up to ``duration_s``; stop early when ``until()`` is true.

    Returns
    -------
    bool
        The last value of ``until()`` (True when it was met), True when no
        predicate was given.
    """
    executor = node.executor
    if executor is None:
        raise ValueError(f"node {node.get_name()!r} has no executor: make it with cli_node()")
    deadline = time.monotonic() + max(duration_s, 0.0)
    while True:
        if until is not None and until():
            return True
        remaining = deadline - time.monotonic()
        if remaining <= 0.0:
            return until is None
        executor.spin_once(timeout_sec=min(SPIN_SLICE_S, remaining))
        if _INTERRUPTS["count"]:
            raise KeyboardInterrupt  # here, between two spin_once calls, never inside one


def settle_graph(node: Any, spin_time_s: float) -> None:
    """Spin until discovery looks complete, for the "list"-type commands.

    Notes
    -----
    There is no daemon holding the graph (ros2cli has one), so each command
    discovers from scratch. Measured here (Fast DDS, loopback): a CLI
    process started right after another one often sees the other
    participants only after about 2-2.5 s, at their next periodic
    announcement (every 3 s), instead of within 0.1-0.5 s. So: spin
    ``spin_time_s``; then keep spinning, at most ``MAX_SETTLE_EXTRA_S``
    more, while no other (non-hidden) node is known yet, while the topic/node snapshot
    still changes (it must be stable for ``SETTLE_S``), or while some other
    node shows no publisher (every rcl node publishes ``/rosout``). An empty
    graph therefore takes ``spin_time_s + MAX_SETTLE_EXTRA_S`` to report.
    """
    spin_for(node, spin_time_s)
    own = (node.get_name(), node.get_namespace())
    state = {"snapshot": None, "since_s": time.monotonic()}

    def settled() -> bool:
        nodes = sorted(node.get_node_names_and_namespaces())
        snapshot = (nodes, sorted((n, tuple(t)) for n, t in node.get_topic_names_and_types()))
        now = time.monotonic()
        if snapshot != state["snapshot"]:
            state["snapshot"], state["since_s"] = snapshot, now
            return False
        # Hidden nodes (other CLI calls, running concurrently) do not count as the graph.
        others = [(name, namespace) for name, namespace in nodes
                  if (name, namespace) != own and not name.startswith(HIDDEN_PREFIX)]
        complete = bool(others) and all(_has_publishers(node, *other) for other in others)
        return complete and now - state["since_s"] >= SETTLE_S

    spin_for(node, MAX_SETTLE_EXTRA_S, until=settled)


def _has_publishers(node: Any, name: str, namespace: str) -> bool:
    try:
        return bool(node.get_publisher_names_and_types_by_node(name, namespace))
    except Exception:  # noqa: BLE001 - the node left the graph meanwhile: nothing to wait for
        return True


def expand_topic(node: Any, topic: str) -> str:
    """Fully qualified name of ``topic`` (relative names are taken from ``/``)."""
    from rclpy.expand_topic_name import expand_topic_name

    return expand_topic_name(topic, node.get_name(), node.get_namespace())


def topic_types(node: Any, topic: str) -> list[str]:
    """Types the graph currently reports for one fully qualified topic."""
    for name, types in node.get_topic_names_and_types():
        if name == topic:
            return list(types)
    return []


def wait_for_topic_type(node: Any, topic: str, timeout_s: float) -> str | None:
    """Type of ``topic`` once a publisher or subscriber shows it, or None on timeout.

    Raises
    ------
    ValueError
        When the graph holds more than one type for the topic.
    """
    spin_for(node, timeout_s, until=lambda: bool(topic_types(node, topic)))
    types = topic_types(node, topic)
    if len(types) > 1:
        raise ValueError(f"topic {topic} has more than one type: {', '.join(types)}; "
                         f"pass the type explicitly")
    return types[0] if types else None


def resolve_type(node: Any, topic: str, type_name: str | None, wait_s: float) -> type:
    """Message class for ``topic``: the given type, else the graph's.

    Raises
    ------
    ValueError
        When the type is invalid or the topic does not show up within ``wait_s``.
    """
    from mavts_ros2_fallback import msg_yaml

    if type_name is None:
        type_name = wait_for_topic_type(node, topic, wait_s)
        if type_name is None:
            raise ValueError(f"WARNING: topic [{topic}] does not appear to be published yet\n"
                             f"Could not determine the type for the passed topic")
    # Give discovery a moment so the QoS can be matched to the publishers: the type may
    # have come from a subscriber, and a reliable reader never hears a best-effort writer.
    spin_for(node, DEFAULT_SPIN_TIME_S + MAX_SETTLE_EXTRA_S,
             until=lambda: bool(node.get_publishers_info_by_topic(topic)))
    return msg_yaml.import_type(type_name)


def qos_for_subscribing(node: Any, topic: str, depth: int,
                        reliability: str | None = None, durability: str | None = None) -> Any:
    """A subscription QoS that matches the topic's current publishers.

    Notes
    -----
    As ros2cli does: reliable only if every publisher offers reliable
    (a reliable reader does not match a best-effort writer), transient-local
    only if every publisher offers it (a transient-local reader does not
    match a volatile writer); with no publisher known yet, reliable +
    volatile. Explicit ``reliability``/``durability`` override the choice.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    offered = [info.qos_profile for info in node.get_publishers_info_by_topic(topic)]
    if reliability is None:
        all_reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
        reliability_policy = ReliabilityPolicy.RELIABLE if all_reliable else ReliabilityPolicy.BEST_EFFORT
    else:
        reliability_policy = ReliabilityPolicy[reliability.upper()]
    if durability is None:
        all_latched = bool(offered) and all(
            q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
        durability_policy = DurabilityPolicy.TRANSIENT_LOCAL if all_latched else DurabilityPolicy.VOLATILE
    else:
        durability_policy = DurabilityPolicy[durability.upper()]
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=reliability_policy, durability=durability_policy)


# Longest wait for a service server to appear and for its answer, unless the command says otherwise.
DEFAULT_SERVICE_TIMEOUT_S = 5.0


def add_service_timeout(parser: Any, meaning: str) -> None:
    """``--timeout SECONDS`` (default :data:`DEFAULT_SERVICE_TIMEOUT_S`) of a command that calls services."""
    from mavts_ros2_fallback.cli_types import positive_float

    parser.add_argument("--timeout", type=positive_float, default=DEFAULT_SERVICE_TIMEOUT_S, metavar="SECONDS",
                        help=f"{meaning} (default {DEFAULT_SERVICE_TIMEOUT_S})")


def wait_future(node: Any, future: Any, timeout_s: float) -> Any:
    """The result of an rclpy ``future`` once done (spinning ``node``), or None after ``timeout_s``."""
    spin_for(node, timeout_s, until=future.done)
    return future.result() if future.done() else None


def wait_for_server(node: Any, client: Any, timeout_s: float) -> bool:
    """Spin until ``client``'s service has a server, at most ``timeout_s``; True when it has."""
    return spin_for(node, timeout_s, until=client.service_is_ready)

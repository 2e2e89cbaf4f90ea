"""``ros2 topic list | info | echo`` (``hz`` and ``pub`` live in their own modules)."""
from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any

from mavts_ros2_fallback import graph, msg_yaml, topic_hz, topic_pub
from mavts_ros2_fallback.cli_types import (EXIT_FAILURE, add_qos_arguments, positive_float,
                                           positive_int)
from mavts_ros2_fallback.graph import DEFAULT_TYPE_WAIT_S

DEFAULT_ECHO_DEPTH = 10


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``topic`` and its verbs."""
    topic = subparsers.add_parser("topic", help="Various topic related sub-commands")
    verbs = topic.add_subparsers(dest="verb", metavar="<verb>", required=True)

    add_list_verb(verbs, "topic", main_list)

    info = verbs.add_parser("info", help="Print information about a topic")
    info.add_argument("topic_name", help="Name of the ROS topic to get info (e.g. '/chatter')")
    add_spin_time(info)
    info.set_defaults(handler=main_info)

    echo = verbs.add_parser("echo", help="Output messages from a topic")
    echo.add_argument("topic_name", help="Name of the ROS topic to listen to (e.g. '/chatter')")
    echo.add_argument("message_type", nargs="?", default=None,
                      help="Type of the ROS message (e.g. 'std_msgs/msg/String'); from the graph if omitted")
    echo.add_argument("--once", action="store_true", help="Print the first message received and then exit")
    echo.add_argument("--timeout", type=positive_float, default=None, metavar="SECONDS",
                      help="Exit when no message arrives for this long: status 1 if none came at all, else 0 "
                           "(fallback extension)")
    echo.add_argument("--spin-time", type=positive_float, default=DEFAULT_TYPE_WAIT_S, metavar="SECONDS",
                      help=f"How long to wait for the topic to appear when the type is not given "
                           f"(default {DEFAULT_TYPE_WAIT_S})")
    echo.add_argument("--field", default=None, help="Echo only this (dotted) field, e.g. 'header.stamp'")
    echo.add_argument("--no-arr", action="store_true", help="Don't print array fields of messages")
    echo.add_argument("--no-str", action="store_true", help="Don't print string fields of messages")
    echo.add_argument("-l", "--truncate-length", type=positive_int, default=msg_yaml.DEFAULT_TRUNCATE_LENGTH,
                      help="Length to truncate arrays and strings to (default 128)")
    echo.add_argument("-f", "--full-length", action="store_true", help="Output all elements of arrays and strings")
    echo.add_argument("--flow-style", action="store_true", help="Print collections in YAML flow style ({a: 1, b: [2, 3]})")
    add_qos_arguments(echo, DEFAULT_ECHO_DEPTH, None, None, matched=True)
    echo.set_defaults(handler=main_echo)

    topic_hz.add_parser(verbs)
    topic_pub.add_parser(verbs)


def add_list_verb(verbs: argparse._SubParsersAction, noun: str, handler: Any) -> None:
    """``<noun> list`` with ros2cli's ``-t``, ``-c/--count-<noun>s``, ``--include-hidden-<noun>s``, ``--spin-time``."""
    lst = verbs.add_parser("list", help=f"Output a list of available {noun}s")
    lst.add_argument("-t", "--show-types", action="store_true", help=f"Additionally show the {noun} type")
    lst.add_argument("-c", f"--count-{noun}s", action="store_true", help=f"Only display the number of {noun}s")
    lst.add_argument(f"--include-hidden-{noun}s", action="store_true", help=f"Consider hidden {noun}s as well")
    add_spin_time(lst)
    lst.set_defaults(handler=handler)


def add_spin_time(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--spin-time", type=positive_float, default=graph.DEFAULT_SPIN_TIME_S,
                        metavar="SECONDS",
                        help=f"Time to wait for graph discovery (default {graph.DEFAULT_SPIN_TIME_S})")


def main_list(args: argparse.Namespace) -> int:
    with graph.cli_node("topic") as node:
        graph.settle_graph(node, args.spin_time)
        topics = sorted(node.get_topic_names_and_types())
    if not args.include_hidden_topics:
        topics = [(n, t) for n, t in topics if not _is_hidden(n)]
    if args.count_topics:
        print(len(topics))
        return 0
    for name, types in topics:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def _is_hidden(topic: str) -> bool:
    return any(part.startswith(graph.HIDDEN_PREFIX) for part in topic.split("/"))


def main_info(args: argparse.Namespace) -> int:
    with graph.cli_node("topic") as node:
        topic = graph.expand_topic(node, args.topic_name)
        graph.spin_for(node, args.spin_time + graph.MAX_SETTLE_EXTRA_S,
                       until=lambda: bool(graph.topic_types(node, topic)))
        graph.settle_graph(node, 0.0)  # the counts need every endpoint of the topic
        types = graph.topic_types(node, topic)
        if not types:
            print(f"Unknown topic '{topic}'", file=sys.stderr)
            return EXIT_FAILURE
        print(f"Type: {'; '.join(types)}")
        print(f"Publisher count: {node.count_publishers(topic)}")
        print(f"Subscription count: {node.count_subscribers(topic)}")
    return 0


def main_echo(args: argparse.Namespace) -> int:
    truncate = None if args.full_length else args.truncate_length
    with graph.cli_node("echo") as node:
        topic = graph.expand_topic(node, args.topic_name)
        try:
            msg_class = graph.resolve_type(node, topic, args.message_type, args.spin_time)
        except ValueError as exc:
            print(str(exc), file=sys.stderr)
            return EXIT_FAILURE
        qos = graph.qos_for_subscribing(node, topic, args.qos_depth,
                                        args.qos_reliability, args.qos_durability)
        state = {"count": 0, "last_s": time.monotonic(), "error": None}

        def on_message(msg: Any) -> None:
            if args.once and state["count"] >= 1:
                return
            try:
                text = _render(msg, args.field, truncate, args.no_arr, args.no_str, args.flow_style)
            except ValueError as exc:
                state["error"] = str(exc)
                return
            sys.stdout.write(text + "---\n")
            sys.stdout.flush()
            state["count"] += 1
            state["last_s"] = time.monotonic()

        node.create_subscription(msg_class, topic, on_message, qos)

        def finished() -> bool:
            if state["error"] is not None or (args.once and state["count"] >= 1):
                return True
            return args.timeout is not None and time.monotonic() - state["last_s"] >= args.timeout

        graph.spin_for(node, math.inf, until=finished)
    if state["error"] is not None:
        print(state["error"], file=sys.stderr)
        return EXIT_FAILURE
    if args.timeout is not None and not (args.once and state["count"] >= 1):
        print(f"no message on {topic} for {args.timeout} s", file=sys.stderr)
        return EXIT_FAILURE if state["count"] == 0 else 0
    return 0


def _render(msg: Any, field: str | None, truncate: int | None,
            no_arr: bool, no_str: bool, flow_style: bool) -> str:
    value = msg_yaml.select_field(msg, field) if field else msg
    if msg_yaml.is_message(value):
        return msg_yaml.message_to_yaml(value, truncate, no_arr, no_str, flow_style)
    return msg_yaml.to_yaml(msg_yaml.to_plain(value, truncate, no_arr, no_str), flow_style)

"""``ros2 service list | type | call``."""
from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from mavts_ros2_fallback import graph, msg_yaml
from mavts_ros2_fallback.cli_types import EXIT_FAILURE, positive_float
from mavts_ros2_fallback.topic_cmd import add_list_verb, add_spin_time


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``service`` and its verbs."""
    service = subparsers.add_parser("service", help="Various service related sub-commands")
    verbs = service.add_subparsers(dest="verb", metavar="<verb>", required=True)

    add_list_verb(verbs, "service", main_list)

    typ = verbs.add_parser("type", help="Output a service's type")
    typ.add_argument("service_name", help="Name of the ROS service to get type (e.g. '/add_two_ints')")
    add_spin_time(typ)
    typ.set_defaults(handler=main_type)

    call = verbs.add_parser("call", help="Call a service")
    call.add_argument("service_name", help="Name of the ROS service to call to (e.g. '/add_two_ints')")
    call.add_argument("service_type", help="Type of the ROS service (e.g. 'std_srvs/srv/Empty')")
    call.add_argument("values", nargs="?", default="{}",
                      help="Values to fill the service request with in YAML format (e.g. '{a: 1, b: 2}')")
    call.add_argument("-r", "--rate", type=positive_float, default=None, metavar="N",
                      help="Repeat the call at a specific rate in Hz (until Ctrl-C)")
    graph.add_service_timeout(call, "Give up (status 1) when no server appears or no answer comes within this "
                                    "time (fallback extension)")
    call.set_defaults(handler=main_call)


def is_hidden(name: str) -> bool:
    """A service is hidden when a part of its name starts with ``_`` (actions' services, the CLI's own)."""
    return any(part.startswith(graph.HIDDEN_PREFIX) for part in name.split("/"))


def services(node: Any, spin_time_s: float, include_hidden: bool) -> list[tuple[str, list[str]]]:
    """(name, types) of every service in the graph, sorted."""
    graph.settle_graph(node, spin_time_s)
    found = sorted(node.get_service_names_and_types())
    return [(n, list(t)) for n, t in found if include_hidden or not is_hidden(n)]


def main_list(args: argparse.Namespace) -> int:
    with graph.cli_node("service") as node:
        found = services(node, args.spin_time, args.include_hidden_services)
    if args.count_services:
        print(len(found))
        return 0
    for name, types in found:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def main_type(args: argparse.Namespace) -> int:
    with graph.cli_node("service") as node:
        name = graph.expand_topic(node, args.service_name)
        graph.spin_for(node, args.spin_time + graph.MAX_SETTLE_EXTRA_S,
                       until=lambda: any(n == name for n, _ in node.get_service_names_and_types()))
        types = [t for n, ts in node.get_service_names_and_types() if n == name for t in ts]
    if not types:
        print(f"Unknown service '{name}'", file=sys.stderr)
        return EXIT_FAILURE
    for type_name in types:
        print(type_name)
    return 0


def main_call(args: argparse.Namespace) -> int:
    try:
        srv_class = msg_yaml.import_type(args.service_type)
        if not hasattr(srv_class, "Request"):
            raise ValueError(f"The passed service type is invalid: {args.service_type!r} is not a service")
        values = msg_yaml.parse_values(args.values or "{}")
    except ValueError as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_FAILURE
    with graph.cli_node("service_call") as node:
        name = graph.expand_topic(node, args.service_name)
        try:
            request = msg_yaml.fill_message(srv_class.Request(), values,
                                            now=lambda: node.get_clock().now().to_msg())
        except ValueError as exc:
            print(str(exc), file=sys.stderr)
            return EXIT_FAILURE
        client = node.create_client(srv_class, name)
        if not client.service_is_ready():
            print("waiting for service to become available...", flush=True)
            if not graph.wait_for_server(node, client, args.timeout):
                print(f"service {name} [{args.service_type}] not available within {args.timeout} s",
                      file=sys.stderr)
                return EXIT_FAILURE
        period_s = None if args.rate is None else 1.0 / args.rate
        while True:
            started_s = time.monotonic()
            print(f"requester: making request: {request!r}\n", flush=True)
            response = graph.wait_future(node, client.call_async(request), args.timeout)
            if response is None:
                print(f"no response from {name} within {args.timeout} s", file=sys.stderr)
                return EXIT_FAILURE
            print(f"response:\n{response!r}\n", flush=True)
            if period_s is None:
                return 0
            graph.spin_for(node, period_s - (time.monotonic() - started_s))

"""``ros2 node list | info``."""
from __future__ import annotations

import argparse
import sys
from typing import Any

from mavts_ros2_fallback import graph
from mavts_ros2_fallback.cli_types import EXIT_FAILURE
from mavts_ros2_fallback.topic_cmd import add_spin_time


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``node`` and its verb."""
    node = subparsers.add_parser("node", help="Various node related sub-commands")
    verbs = node.add_subparsers(dest="verb", metavar="<verb>", required=True)
    lst = verbs.add_parser("list", help="Output a list of available nodes")
    lst.add_argument("-a", "--all", action="store_true", help="Display all nodes even hidden ones")
    lst.add_argument("-c", "--count-nodes", action="store_true", help="Only display the number of nodes")
    add_spin_time(lst)
    lst.set_defaults(handler=main_list)
    info = verbs.add_parser("info", help="Output information about a node")
    info.add_argument("node_name", help="Node name to request information")
    info.add_argument("--include-hidden", action="store_true", help="Display hidden topics, services, and actions")
    add_spin_time(info)
    info.set_defaults(handler=main_info)


def fully_qualified(name: str, namespace: str) -> str:
    """``/ns/name`` of a node (``/name`` in the root namespace)."""
    return f"{namespace.rstrip('/')}/{name}"


def is_hidden(name: str) -> bool:
    return name.startswith(graph.HIDDEN_PREFIX)


def main_list(args: argparse.Namespace) -> int:
    with graph.cli_node("node") as node:
        graph.settle_graph(node, args.spin_time)
        found = node.get_node_names_and_namespaces()
    names = sorted({fully_qualified(n, ns) for n, ns in found if args.all or not is_hidden(n)})
    if args.count_nodes:
        print(len(names))
        return 0
    for name in names:
        print(name)
    return 0


ACTION_INFIX = "/_action/"


def _split_name(fqn: str) -> tuple[str, str]:
    namespace, _, name = fqn.rstrip("/").rpartition("/")
    return name, namespace or "/"


def _actions(services: list[tuple[str, list[str]]]) -> list[tuple[str, str]]:
    """(action, type) from an action's ``<name>/_action/send_goal`` service."""
    found = []
    for name, types in services:
        if name.endswith(f"{ACTION_INFIX}send_goal") and types:
            found.append((name[:-len(f"{ACTION_INFIX}send_goal")], types[0].removesuffix("_SendGoal")))
    return found


def _section(title: str, rows: list[tuple[str, list[str]]], include_hidden: bool) -> None:
    print(f"  {title}:")
    for name, types in sorted(rows):
        if include_hidden or not any(p.startswith(graph.HIDDEN_PREFIX) for p in name.split("/")):
            print(f"    {name}: {', '.join(types)}")


def main_info(args: argparse.Namespace) -> int:
    target = args.node_name if args.node_name.startswith("/") else f"/{args.node_name}"
    name, namespace = _split_name(target)
    with graph.cli_node("node") as node:
        def known() -> bool:
            return (name, namespace) in node.get_node_names_and_namespaces()

        graph.spin_for(node, args.spin_time + graph.MAX_SETTLE_EXTRA_S, until=known)
        if not known():
            print(f"Unable to find node '{target}'", file=sys.stderr)
            return EXIT_FAILURE
        graph.settle_graph(node, 0.0)  # every endpoint of the node, not only the first ones seen
        query: dict[str, Any] = {
            "subscribers": node.get_subscriber_names_and_types_by_node,
            "publishers": node.get_publisher_names_and_types_by_node,
            "servers": node.get_service_names_and_types_by_node,
            "clients": node.get_client_names_and_types_by_node,
        }
        found = {key: [(n, list(t)) for n, t in call(name, namespace)] for key, call in query.items()}
    print(target)
    _section("Subscribers", found["subscribers"], args.include_hidden)
    _section("Publishers", found["publishers"], args.include_hidden)
    # An action's own services (<name>/_action/...) are hidden: shown with --include-hidden only.
    _section("Service Servers", found["servers"], args.include_hidden)
    _section("Service Clients", found["clients"], args.include_hidden)
    _section("Action Servers", [(n, [t]) for n, t in _actions(found["servers"])], args.include_hidden)
    _section("Action Clients", [(n, [t]) for n, t in _actions(found["clients"])], args.include_hidden)
    return 0

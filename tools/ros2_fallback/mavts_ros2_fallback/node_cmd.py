"""``ros2 node list``."""
from __future__ import annotations

import argparse

from mavts_ros2_fallback import graph
from mavts_ros2_fallback.cli_types import positive_float


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``node`` and its verb."""
    node = subparsers.add_parser("node", help="Various node related sub-commands")
    verbs = node.add_subparsers(dest="verb", metavar="<verb>", required=True)
    lst = verbs.add_parser("list", help="Output a list of available nodes")
    lst.add_argument("-a", "--all", action="store_true", help="Display all nodes even hidden ones")
    lst.add_argument("-c", "--count-nodes", action="store_true", help="Only display the number of nodes")
    lst.add_argument("--spin-time", type=positive_float, default=graph.DEFAULT_SPIN_TIME_S,
                     metavar="SECONDS",
                     help=f"Time to wait for graph discovery (default {graph.DEFAULT_SPIN_TIME_S})")
    lst.set_defaults(handler=main_list)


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

"""``ros2 param list | get | set | describe | dump | load`` through the nodes' parameter services.

Every rclpy (and rclcpp) node serves ``<node>/list_parameters``,
``get_parameters``, ``set_parameters`` and ``describe_parameters``
(rcl_interfaces); rclpy's ``AsyncParameterClient`` calls them. A set that the
node refuses (out of range, read only, a start-up-only parameter) prints the
node's reason and exits 1.
"""
from __future__ import annotations

import argparse
import re
import sys
from typing import Any

import yaml

from mavts_ros2_fallback import graph
from mavts_ros2_fallback.cli_types import EXIT_FAILURE

# rcl_interfaces/msg/ParameterType values -> (ros2cli's type word, the field of ParameterValue).
PARAMETER_TYPES: dict[int, tuple[str, str | None]] = {
    0: ("not set", None), 1: ("boolean", "bool_value"), 2: ("integer", "integer_value"),
    3: ("double", "double_value"), 4: ("string", "string_value"), 5: ("byte array", "byte_array_value"),
    6: ("boolean array", "bool_array_value"), 7: ("integer array", "integer_array_value"),
    8: ("double array", "double_array_value"), 9: ("string array", "string_array_value"),
}
# ``ros2 param get``'s line per type: "<Kind> value is: v" / "<Kind> values are: v".
GET_LABELS = {1: "Boolean value is", 2: "Integer value is", 3: "Double value is", 4: "String value is",
              5: "Byte values are", 6: "Boolean values are", 7: "Integer values are", 8: "Double values are",
              9: "String values are"}


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``param`` and its verbs."""
    param = subparsers.add_parser("param", help="Various param related sub-commands")
    verbs = param.add_subparsers(dest="verb", metavar="<verb>", required=True)

    lst = verbs.add_parser("list", help="Output a list of available parameters")
    lst.add_argument("node_name", nargs="?", default=None, help="Name of the ROS node (all nodes if omitted)")
    lst.add_argument("--param-type", action="store_true", help="Print parameter types with parameter names")
    lst.add_argument("--filter", default=None, metavar="REGEX", help="Only list parameters matching this regex")
    lst.add_argument("--include-hidden-nodes", action="store_true", help="Consider hidden nodes as well")
    _common(lst, main_list)

    get = verbs.add_parser("get", help="Get parameter")
    get.add_argument("node_name", help="Name of the ROS node")
    get.add_argument("parameter_name", help="Name of the parameter")
    get.add_argument("--hide-type", action="store_true", help="Hide the type information")
    _common(get, main_get)

    set_ = verbs.add_parser("set", help="Set parameter")
    set_.add_argument("node_name", help="Name of the ROS node")
    set_.add_argument("parameter_name", help="Name of the parameter")
    set_.add_argument("value", help="Value of the parameter (YAML: 1 integer, 1.0 double, true, text, [1, 2])")
    _common(set_, main_set)

    describe = verbs.add_parser("describe", help="Show descriptive information about declared parameters")
    describe.add_argument("node_name", help="Name of the ROS node")
    describe.add_argument("parameter_names", nargs="+", help="Names of the parameters")
    _common(describe, main_describe)

    dump = verbs.add_parser("dump", help="Show all of the parameters of a node in a YAML file format")
    dump.add_argument("node_name", help="Name of the ROS node")
    _common(dump, main_dump)

    load = verbs.add_parser("load", help="Load parameter file for a node")
    load.add_argument("node_name", help="Name of the ROS node")
    load.add_argument("parameter_file", help="Parameter file (the format `ros2 param dump` writes)")
    load.add_argument("--no-use-wildcard", action="store_true",
                      help="Do not load parameters in the '/**' namespace into the node")
    _common(load, main_load)


def _common(parser: argparse.ArgumentParser, handler: Any) -> None:
    graph.add_service_timeout(parser, "Wait for the node's parameter services at most this long")
    parser.set_defaults(handler=handler)


def _fqn(name: str) -> str:
    return name if name.startswith("/") else f"/{name}"


def _client(node: Any, node_name: str, timeout_s: float) -> Any:
    """A parameter client of ``node_name`` whose services answer, or None (message printed)."""
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(node, _fqn(node_name))
    if not graph.spin_for(node, timeout_s, until=client.services_are_ready):
        print(f"Node not found: {_fqn(node_name)} (its parameter services did not answer within {timeout_s} s)",
              file=sys.stderr)
        return None
    return client


def _call(node: Any, future: Any, timeout_s: float, what: str) -> Any:
    result = graph.wait_future(node, future, timeout_s)
    if result is None:
        print(f"no answer to {what} within {timeout_s} s", file=sys.stderr)
    return result


def python_value(value: Any) -> Any:
    """Plain Python of an rcl_interfaces/ParameterValue (lists for arrays; None when not set)."""
    field = PARAMETER_TYPES.get(value.type, ("", None))[1]
    if field is None:
        return None
    raw = getattr(value, field)
    return list(raw) if value.type >= 5 else raw


def main_list(args: argparse.Namespace) -> int:
    pattern = re.compile(args.filter) if args.filter else None
    with graph.cli_node("param") as node:
        if args.node_name:
            names = [_fqn(args.node_name)]
        else:
            graph.settle_graph(node, graph.DEFAULT_SPIN_TIME_S)
            names = sorted(f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces()
                           if args.include_hidden_nodes or not n.startswith(graph.HIDDEN_PREFIX))
        status = 0
        for name in names:
            client = _client(node, name, args.timeout)
            result = None if client is None else _call(node, client.list_parameters(), args.timeout,
                                                        f"list_parameters of {name}")
            if result is None:
                status = EXIT_FAILURE
                continue
            if not args.node_name:
                print(f"{name}:")
            found = sorted(n for n in result.result.names if pattern is None or pattern.search(n))
            types = {}
            if args.param_type and found:
                answer = _call(node, client.get_parameter_types(found), args.timeout, "get_parameter_types")
                types = dict(zip(found, answer.types)) if answer is not None else {}
            for parameter in found:
                kind = f" (type: {PARAMETER_TYPES[types[parameter]][0]})" if parameter in types else ""
                print(f"  {parameter}{kind}")
    return status


def main_get(args: argparse.Namespace) -> int:
    with graph.cli_node("param") as node:
        client = _client(node, args.node_name, args.timeout)
        result = client and _call(node, client.get_parameters([args.parameter_name]), args.timeout,
                                  "get_parameters")
    if not result:
        return EXIT_FAILURE
    value = result.values[0] if result.values else None
    if value is None or value.type == 0:
        print("Parameter not set.", file=sys.stderr)
        return EXIT_FAILURE
    shown = getattr(value, PARAMETER_TYPES[value.type][1])
    print(shown if args.hide_type else f"{GET_LABELS[value.type]}: {shown}")
    return 0


def _report_sets(names: list[str], results: list[Any], per_name: bool) -> int:
    status = 0
    for name, result in zip(names, results):
        head = f"Set parameter {name}" if per_name else "Set parameter"
        if result.successful:
            print(f"{head} successful" + (f": {result.reason}" if result.reason else ""))
        else:
            status = EXIT_FAILURE
            failed = f"Set parameter {name} failed" if per_name else "Setting parameter failed"
            print(failed + (f": {result.reason}" if result.reason else ""), file=sys.stderr)
    return status


def main_set(args: argparse.Namespace) -> int:
    from rcl_interfaces.msg import Parameter
    from rclpy.parameter import get_parameter_value

    parameter = Parameter(name=args.parameter_name, value=get_parameter_value(args.value))
    with graph.cli_node("param") as node:
        client = _client(node, args.node_name, args.timeout)
        result = client and _call(node, client.set_parameters([parameter]), args.timeout, "set_parameters")
    if not result:
        return EXIT_FAILURE
    return _report_sets([args.parameter_name], list(result.results), per_name=False)


def main_describe(args: argparse.Namespace) -> int:
    with graph.cli_node("param") as node:
        client = _client(node, args.node_name, args.timeout)
        result = client and _call(node, client.describe_parameters(args.parameter_names), args.timeout,
                                  "describe_parameters")
    if not result:
        return EXIT_FAILURE
    for descriptor in result.descriptors:
        print(f"Parameter name: {descriptor.name}")
        print(f"  Type: {PARAMETER_TYPES.get(descriptor.type, ('unknown', None))[0]}")
        if descriptor.description:
            print(f"  Description: {descriptor.description}")
        lines = []
        if descriptor.read_only:
            lines.append("Read only: true")
        if descriptor.dynamic_typing:
            lines.append("Dynamic typing: true")
        if descriptor.additional_constraints:
            lines.append(f"Additional constraints: {descriptor.additional_constraints}")
        for bounds in (*descriptor.integer_range, *descriptor.floating_point_range):
            lines += [f"Min value: {bounds.from_value}", f"Max value: {bounds.to_value}"]
            if bounds.step:
                lines.append(f"Step: {bounds.step}")
        if lines:
            print("  Constraints:")
            for line in lines:
                print(f"    {line}")
    return 0


def nested(values: dict[str, Any]) -> dict[str, Any]:
    """``{"a.b": 1}`` -> ``{"a": {"b": 1}}`` (how parameter files write dotted names)."""
    tree: dict[str, Any] = {}
    for name in sorted(values):
        *parents, leaf = name.split(".")
        branch = tree
        for part in parents:
            branch = branch.setdefault(part, {})
        branch[leaf] = values[name]
    return tree


def main_dump(args: argparse.Namespace) -> int:
    with graph.cli_node("param") as node:
        client = _client(node, args.node_name, args.timeout)
        listed = client and _call(node, client.list_parameters(), args.timeout, "list_parameters")
        names = sorted(listed.result.names) if listed else []
        got = listed and _call(node, client.get_parameters(names), args.timeout, "get_parameters")
    if not got:
        return EXIT_FAILURE
    values = {name: python_value(value) for name, value in zip(names, got.values)}
    document = {_fqn(args.node_name): {"ros__parameters": nested(values)}}
    sys.stdout.write(yaml.safe_dump(document, default_flow_style=False, sort_keys=False))
    return 0


def flattened(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}`` (the inverse of :func:`nested`)."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flattened(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def parameters_for(document: Any, node_name: str, use_wildcard: bool) -> dict[str, Any]:
    """The parameters a parameter file gives ``node_name``: ``/**`` first (with the wildcard), then its own.

    Raises
    ------
    ValueError
        When the file is not a mapping of node names to ``ros__parameters`` mappings.
    """
    if not isinstance(document, dict):
        raise ValueError("not a parameter file: expected '<node>: {ros__parameters: {...}}'")
    keys = (["/**"] if use_wildcard else []) + [node_name, node_name.lstrip("/")]
    values: dict[str, Any] = {}
    for key in keys:
        if key not in document:
            continue
        section = document[key]
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
            raise ValueError(f"entry {key!r} has no 'ros__parameters' mapping")
        values.update(flattened(section["ros__parameters"]))
    return values


def main_load(args: argparse.Namespace) -> int:
    from rclpy.parameter import Parameter

    name = _fqn(args.node_name)
    try:
        with open(args.parameter_file, encoding="utf-8") as stream:
            values = parameters_for(yaml.safe_load(stream), name, not args.no_use_wildcard)
        messages = [Parameter(key, value=value).to_parameter_msg() for key, value in values.items()]
    except (OSError, ValueError, TypeError, yaml.YAMLError) as exc:
        print(f"cannot load {args.parameter_file}: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    if not messages:
        print(f"{args.parameter_file} has no parameters for {name}", file=sys.stderr)
        return EXIT_FAILURE
    with graph.cli_node("param") as node:
        client = _client(node, name, args.timeout)
        result = client and _call(node, client.set_parameters(messages), args.timeout, "set_parameters")
    if not result:
        return EXIT_FAILURE
    return _report_sets(list(values), list(result.results), per_name=True)

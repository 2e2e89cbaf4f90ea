"""``ros2 interface show <type>`` and ``ros2 interface list``.

Works from the ``.msg``/``.srv``/``.action`` files the packages install in
``<prefix>/share/<pkg>/<kind>/`` and from the ``rosidl_interfaces`` resource
index; nothing is imported, so it also works where the Python bindings of a
package are not on ``sys.path``.

``show`` prints the definition as written, then, under every field whose
type is a message, that message's fields indented by one tab per level (as
ros2cli does). Comments and blank lines of nested types are left out unless
``--all-comments``; ``--no-comments`` leaves out every comment.
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from mavts_ros2_fallback import ament_index
from mavts_ros2_fallback.cli_types import EXIT_FAILURE
from mavts_ros2_fallback.msg_yaml import INTERFACE_KINDS

PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring"})
# Before packages were namespaced, `Header` meant std_msgs/Header; rosidl still accepts it.
LEGACY_HEADER = ("Header", ("std_msgs", "Header"))
SECTION_SEPARATOR = "---"
INDENT = "\t"
# Nested definitions deeper than this are a cycle (impossible in valid rosidl) or an error.
MAX_NESTING_DEPTH = 32
_ARRAY_OR_BOUND = re.compile(r"(\[[^\]]*\])|(<=\d+)")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``interface`` and its verbs."""
    interface = subparsers.add_parser("interface", help="Show information about ROS interfaces")
    verbs = interface.add_subparsers(dest="verb", metavar="<verb>", required=True)
    show = verbs.add_parser("show", help="Output the interface definition")
    show.add_argument("type", help="Interface type, e.g. 'std_msgs/msg/String' or 'std_msgs/String'")
    comments = show.add_mutually_exclusive_group()
    comments.add_argument("--all-comments", action="store_true",
                          help="Show all comments, including those of nested interfaces")
    comments.add_argument("--no-comments", action="store_true", help="Show no comments or whitespace")
    show.set_defaults(handler=main_show)
    lst = verbs.add_parser("list", help="List all interface types available")
    only = lst.add_mutually_exclusive_group()
    only.add_argument("-m", "--only-msgs", action="store_true", help="Print out only the messages")
    only.add_argument("-s", "--only-srvs", action="store_true", help="Print out only the services")
    only.add_argument("-a", "--only-actions", action="store_true", help="Print out only the actions")
    lst.set_defaults(handler=main_list)


def split_interface_name(type_name: str) -> tuple[str, str | None, str]:
    """``pkg/kind/Name`` -> (pkg, kind, Name); ``pkg/Name`` -> (pkg, None, Name).

    Raises
    ------
    ValueError
        When the name does not have that form.
    """
    parts = type_name.strip("/").split("/")
    if len(parts) == 2 and all(parts):
        return parts[0], None, parts[1]
    if len(parts) == 3 and all(parts) and parts[1] in INTERFACE_KINDS:
        return parts[0], parts[1], parts[2]
    raise ValueError(f"Invalid interface type {type_name!r}: expected 'pkg/msg/Name', "
                     f"'pkg/srv/Name', 'pkg/action/Name' or 'pkg/Name'")


def find_definition(type_name: str) -> tuple[str, str, Path]:
    """(package, kind, path of the definition file) of an interface.

    Raises
    ------
    LookupError
        When no prefix on AMENT_PREFIX_PATH holds it.
    """
    package, kind, name = split_interface_name(type_name)
    prefix = ament_index.package_prefix(package)
    if prefix is None:
        raise LookupError(f"Unknown package '{package}' (not in AMENT_PREFIX_PATH)")
    for candidate_kind in ([kind] if kind else list(INTERFACE_KINDS)):
        path = prefix / "share" / package / candidate_kind / f"{name}.{candidate_kind}"
        if path.is_file():
            return package, candidate_kind, path
    raise LookupError(f"Could not find the interface {prefix / 'share' / package}/"
                      f"{kind or '{msg,srv,action}'}/{name}")


def field_type(line: str) -> str | None:
    """The type token of a field line, None for comments, blanks, constants, separators."""
    code = line.split("#", 1)[0].strip()
    if not code or code == SECTION_SEPARATOR:
        return None
    tokens = code.split()
    if len(tokens) < 2 or "=" in tokens[1] or (len(tokens) > 2 and tokens[2].startswith("=")):
        return None  # a constant: TYPE NAME=VALUE
    return tokens[0]


def nested_message(type_token: str, package: str) -> tuple[str, str] | None:
    """(pkg, Name) of a field type that is a message, None for primitives."""
    base = _ARRAY_OR_BOUND.sub("", type_token)
    if base in PRIMITIVE_TYPES:
        return None
    if base == LEGACY_HEADER[0]:
        return LEGACY_HEADER[1]
    parts = base.split("/")
    if len(parts) == 1:
        return package, parts[0]
    return parts[0], parts[-1]


def render(type_name: str, all_comments: bool = False, no_comments: bool = False) -> str:
    """Text ``ros2 interface show`` prints (without the final newline)."""
    package, _kind, path = find_definition(type_name)
    out: list[str] = []
    _render_lines(path.read_text(encoding="utf-8").splitlines(), package, 0, out,
                  keep_comments=not no_comments, all_comments=all_comments and not no_comments)
    return "\n".join(out)


def _render_lines(lines: list[str], package: str, depth: int, out: list[str],
                  keep_comments: bool, all_comments: bool) -> None:
    if depth > MAX_NESTING_DEPTH:
        raise LookupError(f"interface nesting deeper than {MAX_NESTING_DEPTH} in package '{package}'")
    nested_keeps_comments = keep_comments and (depth == 0 or all_comments)
    for line in lines:
        text = line.rstrip()
        if not nested_keeps_comments:
            text = text.split("#", 1)[0].rstrip()
            if not text:
                continue
        out.append(INDENT * depth + text)
        token = field_type(line)
        target = nested_message(token, package) if token else None
        if target is None:
            continue
        child_package, child_name = target
        _pkg, _kind, child_path = find_definition(f"{child_package}/msg/{child_name}")
        _render_lines(child_path.read_text(encoding="utf-8").splitlines(), child_package,
                      depth + 1, out, keep_comments, all_comments)


def main_show(args: argparse.Namespace) -> int:
    try:
        text = render(args.type, args.all_comments, args.no_comments)
    except (ValueError, LookupError) as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_FAILURE
    print(text)
    return 0


def interface_names() -> dict[str, list[str]]:
    """kind -> sorted ``pkg/kind/Name`` of every interface in the resource index."""
    names: dict[str, list[str]] = {kind: [] for kind in INTERFACE_KINDS}
    for package in ament_index.resources(ament_index.INTERFACES_RESOURCE):
        content = ament_index.resource_content(ament_index.INTERFACES_RESOURCE, package) or ""
        for entry in content.splitlines():
            kind, _, file_name = entry.strip().partition("/")
            stem, dot, extension = file_name.rpartition(".")
            if kind in names and dot and extension == kind:
                names[kind].append(f"{package}/{kind}/{stem}")
    return {kind: sorted(set(v)) for kind, v in names.items()}


def main_list(args: argparse.Namespace) -> int:
    names = interface_names()
    titles = {"msg": "Messages", "srv": "Services", "action": "Actions"}
    wanted = [k for k, flag in (("msg", args.only_msgs), ("srv", args.only_srvs),
                                ("action", args.only_actions)) if flag] or list(INTERFACE_KINDS)
    for kind in wanted:
        print(f"{titles[kind]}:")
        for name in names[kind]:
            print(f"    {name}")
    return 0

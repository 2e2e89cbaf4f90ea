"""ROS message definitions as rosbag2 stores them, and the raw header stamp of a CDR message (ROS-free).

A recording carries, per type, the full ``ros2msg`` definition: the type's own
``.msg`` text, then each (transitive) dependency once, depth first, after a line
of 80 ``=`` and ``MSG: pkg/Name``. That is what ``ros2 bag``, rosbags, mcap-ros2
and Foxglove parse to decode the CDR bytes without the message packages. The
texts come from ``share/<pkg>/msg/<Name>.msg`` over ``AMENT_PREFIX_PATH``, which
every installed message package (the wheels, /opt/ros/jazzy, the workspace) has.
"""
from __future__ import annotations

import os
import re
import struct
from pathlib import Path

DEFINITION_SEPARATOR = "=" * 80
PRIMITIVE_TYPES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                             "int32", "uint32", "int64", "uint64", "string", "wstring"})
_ARRAY_SUFFIX = re.compile(r"\[[^\]]*\]$")
_BOUNDED_STRING = re.compile(r"^(w?string)<=\d+$")
# A CDR stream starts with a 4-byte encapsulation header; byte 1 = 1 means little endian.
CDR_HEADER_BYTES = 4
CDR_LITTLE_ENDIAN = 1


def ament_prefixes() -> list[str]:
    """The install prefixes of ``AMENT_PREFIX_PATH``, in search order."""
    return [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]


def _field_types(text: str) -> list[str]:
    """Non-primitive field types of a .msg text (constants and comments skipped), in order."""
    types = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) < 2 or "=" in parts[1] or (len(parts) > 2 and parts[2].startswith("=")):
            continue  # a constant: always primitive
        base = _ARRAY_SUFFIX.sub("", parts[0])
        if _BOUNDED_STRING.match(base) or base in PRIMITIVE_TYPES:
            continue
        types.append(base)
    return types


def _qualify(type_name: str, package: str) -> str:
    """``pkg/Name`` of a field type as written in a .msg of ``package``."""
    if type_name == "Header":
        return "std_msgs/Header"
    if "/" not in type_name:
        return f"{package}/{type_name}"
    parts = type_name.split("/")
    return f"{parts[0]}/{parts[-1]}"


def find_msg_file(type_name: str, prefixes: list[str]) -> Path:
    """The ``share/<pkg>/msg/<Name>.msg`` of ``pkg/Name`` or ``pkg/msg/Name`` over the ament prefixes."""
    parts = type_name.split("/")
    package, name = parts[0], parts[-1]
    for prefix in prefixes:
        candidate = Path(prefix) / "share" / package / "msg" / f"{name}.msg"
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"no {package}/msg/{name}.msg under AMENT_PREFIX_PATH ({len(prefixes)} prefixes)")


def message_definition(type_name: str, prefixes: list[str] | None = None) -> str:
    """Full ros2msg definition of ``pkg/msg/Name`` in rosbag2's concatenated format.

    The type's own text first, then every (transitive) dependency once, depth
    first, each after the 80-``=`` separator line and ``MSG: pkg/Name``.

    Raises
    ------
    FileNotFoundError
        When the ``.msg`` of the type or of one of its dependencies is not installed.
    """
    if prefixes is None:
        prefixes = ament_prefixes()
    root = type_name.split("/")
    root_text = find_msg_file(type_name, prefixes).read_text()
    seen: set[str] = {f"{root[0]}/{root[-1]}"}
    parts = [root_text.rstrip("\n")]

    def visit(text: str, package: str) -> None:
        for field_type in _field_types(text):
            qualified = _qualify(field_type, package)
            if qualified in seen:
                continue
            seen.add(qualified)
            dep_text = find_msg_file(qualified, prefixes).read_text()
            parts.append(f"{DEFINITION_SEPARATOR}\nMSG: {qualified}\n{dep_text.rstrip(chr(10))}")
            visit(dep_text, qualified.split("/")[0])

    visit(root_text, root[0])
    return "\n".join(parts) + "\n"


def starts_with_header(definition: str) -> bool:
    """True when the first field of the root type is a std_msgs/Header (its stamp is readable raw)."""
    for line in definition.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) >= 2 and "=" in line:
            continue
        return parts[0] in ("std_msgs/Header", "std_msgs/msg/Header", "Header")
    return False


def header_stamp_ns(data: bytes) -> int | None:
    """Header stamp [ns since epoch] of a CDR message whose first field is a Header, else None."""
    if len(data) < CDR_HEADER_BYTES + 8:
        return None
    order = "<" if data[1] == CDR_LITTLE_ENDIAN else ">"
    sec, nanosec = struct.unpack_from(f"{order}iI", data, CDR_HEADER_BYTES)
    return sec * 1_000_000_000 + nanosec

"""The *recorder* node: every topic of its namespace into a rosbag2-compatible MCAP file.

Topics are found with ``get_topic_names_and_types`` and looked for again every
``rescan_period_s``, so late publishers are recorded too. Each subscription
is ``raw`` (the serialized CDR bytes go to the file untouched: no Python
decode/encode per message, which keeps the node cheap at 100 Hz x several
topics) with a QoS compatible with the publishers seen: reliable only when
every publisher is reliable, transient local only when every publisher is.

File layout (what ``ros2 bag info`` and Foxglove expect from rosbag2's MCAP
storage): profile ``ros2``; one schema per type, named ``pkg/msg/Name``,
encoding ``ros2msg``, with the full definition text (the type's ``.msg``,
then each dependency after a line of 80 ``=`` and ``MSG: pkg/Name``);
channels with message encoding ``cdr``. ``log_time`` is the receive time,
``publish_time`` the header stamp where the type starts with a Header.
On SIGINT/SIGTERM the file is finished (summary and index written), so it is
valid after a Ctrl-C.
"""
from __future__ import annotations

import importlib
import os
import re
import struct
import sys
import time
from pathlib import Path

from mavts_controller.nodes.node_params import ParameterError, ParamSpec, declare_parameters, run_nodes
from mcap.writer import CompressionType, Writer
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

DEFINITION_SEPARATOR = "=" * 80
PRIMITIVE_TYPES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                             "int32", "uint32", "int64", "uint64", "string", "wstring"})
_ARRAY_SUFFIX = re.compile(r"\[[^\]]*\]$")
_BOUNDED_STRING = re.compile(r"^(w?string)<=\d+$")
# The receive queue per topic: deep enough that a 100 Hz reliable topic
# survives a 1 s stall of this process without blocking its publisher.
RECORD_QUEUE_DEPTH = 100
STATS_PERIOD_S = 5.0
# A CDR stream starts with a 4-byte encapsulation header; byte 1 = 1 means little endian.
CDR_HEADER_BYTES = 4
CDR_LITTLE_ENDIAN = 1

PARAMETERS = (
    ParamSpec("output_path", "recording.mcap", "path", "MCAP file to write (its directory must exist)"),
    ParamSpec("extra_topics", ["/rosout"], "", "absolute topics recorded besides the namespace's"),
    ParamSpec("rescan_period_s", 1.0, "s", "period of the search for new topics", 0.1, 60.0),
)


# ----------------------------------------------------------------------------- definitions (ROS-free)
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
    """
    if prefixes is None:
        prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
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


def message_class(type_name: str) -> type:
    """The generated Python class of ``pkg/msg/Name`` (rosidl_runtime_py is not available everywhere)."""
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


# ----------------------------------------------------------------------------- node
class RecorderNode(Node):
    """Subscribes to every topic of its namespace (plus ``extra_topics``) and writes the MCAP."""

    def __init__(self) -> None:
        super().__init__("recorder")
        self._values = declare_parameters(self, PARAMETERS)
        self._path = Path(self._values["output_path"])
        if not self._path.parent.is_dir():
            raise ParameterError(f"parameter 'output_path' = {str(self._path)!r}: directory does not exist")
        self._file = open(self._path, "wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="mavts recorder (mcap-python)")
        self._schemas: dict[str, int] = {}
        self._stamped: set[str] = set()  # types whose first field is a Header
        self._channels: dict[str, int] = {}
        self._recorded: dict[str, object] = {}
        self._counts: dict[str, int] = {}
        self._finished = False
        namespace = self.get_namespace().rstrip("/")
        self._prefix = namespace + "/"
        self._extra = {t for t in self._values["extra_topics"] if t}
        self.create_timer(self._values["rescan_period_s"], self._scan)
        self.create_timer(STATS_PERIOD_S, self._stats)
        self._scan()
        self.get_logger().info(f"recorder ready: topics under {self._prefix} -> {self._path}")

    def _qos_for(self, topic: str) -> QoSProfile | None:
        publishers = self.get_publishers_info_by_topic(topic)
        if not publishers:
            return None
        reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
        latched = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=RECORD_QUEUE_DEPTH,
                          reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)

    def _scan(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recorded or not (topic.startswith(self._prefix) or topic in self._extra):
                continue
            if len(types) != 1:
                self.get_logger().warning(f"{topic} has {len(types)} types {types}: not recorded",
                                          throttle_duration_sec=30.0)
                continue
            qos = self._qos_for(topic)
            if qos is None:
                continue  # only subscribers so far: look again at the next scan
            try:
                self._subscribe(topic, types[0], qos)
            except (FileNotFoundError, ImportError, AttributeError, ValueError) as error:
                self.get_logger().warning(f"{topic} ({types[0]}) not recorded: {error}", throttle_duration_sec=30.0)

    def _subscribe(self, topic: str, type_name: str, qos: QoSProfile) -> None:
        if type_name not in self._schemas:
            definition = message_definition(type_name)
            self._schemas[type_name] = self._writer.register_schema(type_name, "ros2msg", definition.encode())
            if starts_with_header(definition):
                self._stamped.add(type_name)
        self._channels[topic] = self._writer.register_channel(topic, "cdr", self._schemas[type_name])
        stamped = type_name in self._stamped
        self._counts[topic] = 0
        self._recorded[topic] = self.create_subscription(
            message_class(type_name), topic, lambda data, t=topic, s=stamped: self._write(t, data, s), qos, raw=True)
        self.get_logger().info(f"recording {topic} [{type_name}] ({qos.reliability.name.lower()}, "
                               f"{qos.durability.name.lower()})")

    def _write(self, topic: str, data: bytes, stamped: bool) -> None:
        if self._finished:
            return
        receive_ns = time.time_ns()
        publish_ns = header_stamp_ns(data) if stamped else None
        self._writer.add_message(self._channels[topic], log_time=receive_ns,
                                 publish_time=publish_ns if publish_ns and publish_ns > 0 else receive_ns,
                                 data=data, sequence=self._counts[topic])
        self._counts[topic] += 1

    def _stats(self) -> None:
        self.get_logger().info(f"recorded {sum(self._counts.values())} messages on {len(self._counts)} topics")

    def finish(self) -> None:
        """Write the MCAP summary and close the file (idempotent)."""
        if self._finished:
            return
        self._finished = True
        self._writer.finish()
        self._file.close()
        self.get_logger().info(f"recording closed: {sum(self._counts.values())} messages, "
                               f"{len(self._counts)} topics in {self._path}")

    def destroy_node(self) -> None:
        try:
            self.finish()  # however the node stops, the MCAP gets its summary
        finally:
            super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_nodes([RecorderNode], "recorder", args)


if __name__ == "__main__":
    sys.exit(main())

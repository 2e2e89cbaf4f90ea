"""The ROS side of a bag: rclpy QoS <-> rosbag2 records, and a topic recorder any node can carry.

:class:`TopicRecorder` is what the *recorder* node and ``ros2 bag record`` (the
pip platform's fallback) share: it finds topics with
``get_topic_names_and_types`` (again every rescan, so late publishers are
recorded too), subscribes ``raw`` (the serialized CDR bytes go to the bag
untouched: no Python decode/encode per message, which keeps it cheap at 100 Hz x
several topics) with a QoS that matches every publisher seen, and writes into a
:class:`mavts_bringup.bag.BagWriter` with the publishers' offered QoS profiles
and type hash.
"""
from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mavts_bringup.bag import BagWriter, qos_record
from mavts_bringup.msg_definitions import header_stamp_ns, message_definition, starts_with_header

# The receive queue per topic: deep enough that a 100 Hz reliable topic
# survives a 1 s stall of the recording process without blocking its publisher.
RECORD_QUEUE_DEPTH = 100
# Discovery does not carry history and depth: a replayed topic whose recorded
# profile says "unknown" keeps this many messages.
PLAY_QUEUE_DEPTH = 100
INFINITE_NS = 9223372036854775807


def message_class(type_name: str) -> type:
    """The generated Python class of ``pkg/msg/Name`` (rosidl_runtime_py is not available everywhere)."""
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def _ns(duration: Duration) -> int | None:
    ns = int(duration.nanoseconds)
    return None if ns in (0, INFINITE_NS) else ns


def qos_to_record(profile: QoSProfile) -> dict[str, Any]:
    """rosbag2's version-9 record of one offered QoS profile (zero or infinite durations as infinite)."""
    return qos_record(profile.history.name.lower(), profile.depth, profile.reliability.name.lower(),
                      profile.durability.name.lower(), deadline_ns=_ns(profile.deadline),
                      lifespan_ns=_ns(profile.lifespan), liveliness=profile.liveliness.name.lower(),
                      lease_ns=_ns(profile.liveliness_lease_duration),
                      avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions)


def matching_qos(reliable: list[bool], latched: list[bool], depth: int) -> QoSProfile:
    """A keep-last QoS that matches every endpoint: reliable (transient local) only if all of them are."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable and all(reliable)
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched and all(latched)
                      else DurabilityPolicy.VOLATILE)


def playback_qos(records: list[dict[str, Any]]) -> QoSProfile:
    """The QoS a replayed topic is published with: the recorded publishers' (reliable / latched when all were).

    A single recorded profile is kept as it was (history, depth where known, reliability, durability,
    lifespan and deadline); several are merged as rosbag2 does.
    """
    reliable = [r.get("reliability") == "reliable" for r in records] or [True]
    latched = [r.get("durability") == "transient_local" for r in records] or [False]
    depths = [int(r.get("depth", 0)) for r in records if r.get("history") == "keep_last"]
    profile = matching_qos(reliable, latched, max(depths, default=0) or PLAY_QUEUE_DEPTH)
    if len(records) == 1:
        for name in ("deadline", "lifespan"):
            value = records[0].get(name) or {}
            ns = int(value.get("sec", 0)) * 1_000_000_000 + int(value.get("nsec", 0))
            if 0 < ns < INFINITE_NS:
                setattr(profile, name, Duration(nanoseconds=ns))
    return profile


class TopicRecorder:
    """Records the topics of ``node``'s graph that ``wanted(topic)`` accepts into ``writer``.

    Parameters
    ----------
    node
        The node whose subscriptions receive the messages (its executor must spin).
    writer
        The open bag.
    wanted
        Predicate on fully qualified topic names.
    on_event
        Called with a line of text for each topic subscribed or skipped (the caller's logger).
    """

    def __init__(self, node: Node, writer: BagWriter, wanted: Callable[[str], bool],
                 on_event: Callable[[str], None]) -> None:
        self._node, self._writer, self._wanted, self._say = node, writer, wanted, on_event
        self._subscriptions: dict[str, Any] = {}
        self._definitions: dict[str, tuple[str, bool]] = {}  # per type: definition, first field a Header
        self._skipped: set[str] = set()

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per recorded topic."""
        return self._writer.topic_counts

    def scan(self) -> None:
        """Subscribe to every wanted topic that has a publisher and is not recorded yet."""
        for topic, types in self._node.get_topic_names_and_types():
            if topic in self._subscriptions or not self._wanted(topic):
                continue
            if len(types) != 1:
                self._skip(topic, f"{topic} has {len(types)} types {types}: not recorded")
                continue
            publishers = self._node.get_publishers_info_by_topic(topic)
            if not publishers:
                continue  # only subscribers so far: look again at the next scan
            try:
                self._subscribe(topic, types[0], publishers)
            except (FileNotFoundError, ImportError, AttributeError, ValueError) as error:
                self._skip(topic, f"{topic} ({types[0]}) not recorded: {error}")

    def _skip(self, topic: str, reason: str) -> None:
        if topic not in self._skipped:  # said once, not at every scan
            self._skipped.add(topic)
            self._say(reason)

    def _subscribe(self, topic: str, type_name: str, publishers: list[Any]) -> None:
        if type_name not in self._definitions:
            text = message_definition(type_name)
            self._definitions[type_name] = (text, starts_with_header(text))
        definition, stamped = self._definitions[type_name]
        qos = matching_qos([p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers],
                           [p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers],
                           RECORD_QUEUE_DEPTH)
        type_hash = str(publishers[0].topic_type_hash) if hasattr(publishers[0], "topic_type_hash") else ""
        cls = message_class(type_name)
        self._writer.add_topic(topic, type_name, definition, [qos_to_record(p.qos_profile) for p in publishers],
                               type_hash)
        self._subscriptions[topic] = self._node.create_subscription(
            cls, topic, lambda data, t=topic, s=stamped: self._write(t, data, s), qos, raw=True)
        self._say(f"recording {topic} [{type_name}] ({qos.reliability.name.lower()}, "
                  f"{qos.durability.name.lower()})")

    def _write(self, topic: str, data: bytes, stamped: bool) -> None:
        receive_ns = time.time_ns()
        publish_ns = header_stamp_ns(data) if stamped else None
        self._writer.write(topic, data, receive_ns, publish_ns if publish_ns and publish_ns > 0 else None)

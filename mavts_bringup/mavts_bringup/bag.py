"""rosbag2 bags with MCAP storage: one writer and one reader for the recorder, ``ros2 bag`` and the metrics.

ROS-free (mcap, mcap-ros2-support and PyYAML): the messages stay serialized
CDR bytes, their types are described by the ``ros2msg`` definitions of
:mod:`mavts_bringup.msg_definitions`, QoS profiles are plain dicts.

A bag is a directory, as ``ros2 bag record`` writes it::

    DIR/
      metadata.yaml        rosbag2_bagfile_information, version 9 (Jazzy)
      DIR_0.mcap           profile ros2; schemas ros2msg; channels cdr

``metadata.yaml`` holds what ``ros2 bag info`` and rosbags read: storage
identifier ``mcap``, starting time and duration [ns, from the log times],
message count, per topic its type, serialization format, offered QoS profiles
and type hash with its message count, and the file list. The MCAP's channels
carry the offered QoS profiles and type hash as metadata too (rosbag2's MCAP
plugin reads them from there), and the file ends with rosbag2's ``rosbag2``
metadata record. Timestamps: ``log_time`` is the receive time [ns since the
epoch], ``publish_time`` the header stamp for stamped types (else the receive
time).

The MCAP file is only valid once :meth:`BagWriter.close` wrote its summary;
``metadata.yaml`` is written there too, so a bag without it was not closed.
"""
from __future__ import annotations

import heapq
import io
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.writer import CompressionType, Writer

METADATA_FILE = "metadata.yaml"
METADATA_VERSION = 9  # rosbag2 in Jazzy: QoS profiles as a YAML sequence with lower-case policy names
STORAGE_IDENTIFIER = "mcap"
SERIALIZATION_FORMAT = "cdr"
ROS_DISTRO = "jazzy"
# rclcpp's "infinite" duration as rosbag2 writes it (INT64_MAX ns).
INFINITE_DURATION = {"sec": 9223372036, "nsec": 854775807}
QOS_KEYS = ("history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
            "liveliness_lease_duration", "avoid_ros_namespace_conventions")


class BagError(ValueError):
    """A bag directory that cannot be written or read (the message names the path and what is wrong)."""


def duration_record(nanoseconds: int) -> dict[str, int]:
    """``{sec, nsec}`` of a duration [ns] as rosbag2's QoS records hold it."""
    sec, nsec = divmod(int(nanoseconds), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def qos_record(history: str, depth: int, reliability: str, durability: str, *,
               deadline_ns: int | None = None, lifespan_ns: int | None = None, liveliness: str = "automatic",
               lease_ns: int | None = None, avoid_ros_namespace_conventions: bool = False) -> dict[str, Any]:
    """One offered QoS profile in rosbag2's version-9 form (policy names lower case, durations {sec, nsec}).

    ``None`` durations are infinite (the ROS default).
    """
    def time(ns: int | None) -> dict[str, int]:
        return dict(INFINITE_DURATION) if ns is None else duration_record(ns)

    return {"history": history, "depth": int(depth), "reliability": reliability, "durability": durability,
            "deadline": time(deadline_ns), "lifespan": time(lifespan_ns), "liveliness": liveliness,
            "liveliness_lease_duration": time(lease_ns),
            "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions)}


@dataclass
class _Topic:
    name: str
    type_name: str
    offered_qos: list[dict[str, Any]]
    type_hash: str
    channel_id: int
    count: int = 0


@dataclass
class _Span:
    """First and last log time [ns] and message count of a file or a bag."""

    first_ns: int | None = None
    last_ns: int | None = None
    count: int = 0

    def add(self, t_ns: int) -> None:
        self.first_ns = t_ns if self.first_ns is None else min(self.first_ns, t_ns)
        self.last_ns = t_ns if self.last_ns is None else max(self.last_ns, t_ns)
        self.count += 1

    @property
    def start_ns(self) -> int:
        return self.first_ns or 0

    @property
    def duration_ns(self) -> int:
        return (self.last_ns - self.first_ns) if self.first_ns is not None else 0


@dataclass
class BagWriter:
    """Writes one rosbag2 directory: topics are added as they are found, messages as they arrive.

    Parameters
    ----------
    directory
        The bag directory to create; it must not exist, its parent must.
    library
        Writer name stored in the MCAP header.
    """

    directory: Path
    library: str = "mavts bag writer (mcap-python)"
    _topics: dict[str, _Topic] = field(default_factory=dict, init=False)
    _schemas: dict[str, int] = field(default_factory=dict, init=False)
    _span: _Span = field(default_factory=_Span, init=False)
    _closed: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        self.directory = Path(self.directory)
        if self.directory.exists():
            raise BagError(f"bag directory {str(self.directory)!r} already exists (a bag is never overwritten)")
        if not self.directory.parent.is_dir():
            raise BagError(f"bag directory {str(self.directory)!r}: parent directory does not exist")
        self.directory.mkdir()
        self.file_name = f"{self.directory.name}_0.mcap"
        self._stream = open(self.directory / self.file_name, "wb")
        self._writer = Writer(self._stream, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library=self.library)

    @property
    def topics(self) -> dict[str, str]:
        """Type name per topic added so far."""
        return {name: topic.type_name for name, topic in self._topics.items()}

    @property
    def topic_counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return {name: topic.count for name, topic in self._topics.items()}

    @property
    def message_count(self) -> int:
        return self._span.count

    def add_topic(self, topic: str, type_name: str, definition: str,
                  offered_qos: Iterable[dict[str, Any]] = (), type_hash: str = "") -> None:
        """Register ``topic`` of ``type_name`` (``pkg/msg/Name``) with its ros2msg ``definition``.

        Raises
        ------
        BagError
            When the topic is already registered or a QoS profile lacks one of :data:`QOS_KEYS`.
        """
        if topic in self._topics:
            raise BagError(f"topic {topic!r} is already in bag {str(self.directory)!r}")
        offered = [dict(q) for q in offered_qos]
        for profile in offered:
            missing = [k for k in QOS_KEYS if k not in profile]
            if missing:
                raise BagError(f"topic {topic!r}: offered QoS profile lacks {', '.join(missing)}")
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(type_name, "ros2msg", definition.encode())
        metadata = {"offered_qos_profiles": _dump_yaml(offered), "topic_type_hash": type_hash}
        channel = self._writer.register_channel(topic, SERIALIZATION_FORMAT, self._schemas[type_name], metadata)
        self._topics[topic] = _Topic(topic, type_name, offered, type_hash, channel)

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one serialized message of a registered ``topic`` (ignored once the bag is closed)."""
        if self._closed:
            return
        entry = self._topics[topic]
        self._writer.add_message(entry.channel_id, log_time=int(log_time_ns), data=data,
                                 publish_time=int(publish_time_ns if publish_time_ns else log_time_ns),
                                 sequence=entry.count)
        entry.count += 1
        self._span.add(int(log_time_ns))

    def metadata(self) -> dict[str, Any]:
        """The ``rosbag2_bagfile_information`` of what was written so far."""
        span = self._span
        topics = [{"topic_metadata": {"name": t.name, "type": t.type_name,
                                      "serialization_format": SERIALIZATION_FORMAT,
                                      "offered_qos_profiles": t.offered_qos, "type_description_hash": t.type_hash},
                   "message_count": t.count} for t in self._topics.values()]
        return {"rosbag2_bagfile_information": {
            "version": METADATA_VERSION, "storage_identifier": STORAGE_IDENTIFIER,
            "duration": {"nanoseconds": span.duration_ns},
            "starting_time": {"nanoseconds_since_epoch": span.start_ns},
            "message_count": span.count, "topics_with_message_count": topics,
            "compression_format": "", "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [{"path": self.file_name, "starting_time": {"nanoseconds_since_epoch": span.start_ns},
                       "duration": {"nanoseconds": span.duration_ns}, "message_count": span.count}],
            "custom_data": None, "ros_distro": ROS_DISTRO}}

    def close(self) -> dict[str, Any]:
        """Finish the MCAP (summary, index) and write ``metadata.yaml``; idempotent. Returns the metadata."""
        metadata = self.metadata()
        if self._closed:
            return metadata
        self._closed = True
        text = _dump_yaml(metadata)
        try:
            self._writer.add_metadata("rosbag2", {"serialized_metadata": text, "ROS_DISTRO": ROS_DISTRO})
            self._writer.finish()
        finally:
            self._stream.close()
        (self.directory / METADATA_FILE).write_text(text, encoding="utf-8")
        return metadata

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def _dump_yaml(value: Any) -> str:
    stream = io.StringIO()
    yaml.safe_dump(value, stream, sort_keys=False, default_flow_style=False)
    return stream.getvalue()


# ----------------------------------------------------------------------------- reading
@dataclass(frozen=True)
class BagTopic:
    """One topic of a bag as its metadata describes it."""

    name: str
    type_name: str
    message_count: int
    offered_qos: list[dict[str, Any]]
    serialization_format: str


@dataclass(frozen=True)
class BagInfo:
    """The parsed ``metadata.yaml`` of a bag directory."""

    directory: Path
    storage_identifier: str
    files: list[Path]
    start_ns: int
    duration_ns: int
    message_count: int
    topics: list[BagTopic]
    file_sizes: list[int]


def read_info(directory: str | Path) -> BagInfo:
    """Parse ``DIR/metadata.yaml``.

    Raises
    ------
    BagError
        When the directory has no metadata (not a bag, or not closed), a key is missing, the storage is
        not MCAP or a listed file is absent.
    """
    directory = Path(directory)
    path = directory / METADATA_FILE
    if not path.is_file():
        raise BagError(f"{str(directory)!r} is not a bag: no {METADATA_FILE} (a bag being recorded gets it "
                       f"when the recording is closed)")
    try:
        info = yaml.safe_load(path.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
        storage = info["storage_identifier"]
        files = [directory / Path(p).name for p in info["relative_file_paths"]]
        topics = [BagTopic(t["topic_metadata"]["name"], t["topic_metadata"]["type"], int(t["message_count"]),
                           _offered(t["topic_metadata"].get("offered_qos_profiles", [])),
                           t["topic_metadata"].get("serialization_format", SERIALIZATION_FORMAT))
                  for t in info["topics_with_message_count"]]
        start_ns = int(info["starting_time"]["nanoseconds_since_epoch"])
        duration_ns = int(info["duration"]["nanoseconds"])
        count = int(info["message_count"])
    except (KeyError, TypeError) as exc:
        raise BagError(f"{path}: key {exc} missing or malformed") from None
    if storage != STORAGE_IDENTIFIER:
        raise BagError(f"{path}: storage_identifier {storage!r} is not supported (only {STORAGE_IDENTIFIER!r})")
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        raise BagError(f"{path}: listed files missing: {', '.join(missing)}")
    return BagInfo(directory, storage, files, start_ns, duration_ns, count, topics,
                   [f.stat().st_size for f in files])


def _offered(value: Any) -> list[dict[str, Any]]:
    # Versions before 9 store the profiles as one YAML string.
    return list(yaml.safe_load(value) or []) if isinstance(value, str) else list(value or [])


def iter_raw(directory: str | Path, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, int, bytes]]:
    """(topic, log time [ns], publish time [ns], CDR bytes) of every message, in log-time order."""
    from mcap.reader import make_reader

    info = read_info(directory)
    wanted = None if topics is None else list(topics)
    streams = [open(path, "rb") for path in info.files]
    try:
        readers = [make_reader(stream) for stream in streams]
        iterators = [reader.iter_messages(topics=wanted, log_time_order=True) for reader in readers]
        merged = heapq.merge(*iterators, key=lambda row: row[2].log_time)
        for _schema, channel, message in merged:
            yield channel.topic, message.log_time, message.publish_time, message.data
    finally:
        for stream in streams:
            stream.close()


def iter_decoded(directory: str | Path, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, int, Any]]:
    """(topic, log time [ns], publish time [ns], decoded message) from the definitions in the bag.

    The messages are mcap-ros2-support's dynamic objects (attribute access as on the ROS classes), so no
    message package is needed.
    """
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    info = read_info(directory)
    wanted = None if topics is None else list(topics)
    for path in info.files:
        with open(path, "rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _schema, channel, message, decoded in reader.iter_decoded_messages(topics=wanted):
                yield channel.topic, message.log_time, message.publish_time, decoded

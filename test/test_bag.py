"""The bag writer and reader (mavts_bringup.bag): rosbag2 metadata, MCAP storage, rosbags and mcap-ros2 read it."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from ros_harness import rclpy  # noqa: F401  - first: fails this module, saying why, where rclpy is missing
from geometry_msgs.msg import PoseStamped
from mavts_bringup.bag import BagError, BagWriter, iter_decoded, iter_raw, qos_record, read_info
from mavts_bringup.msg_definitions import message_definition
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from std_msgs.msg import String
from visualization_msgs.msg import Marker, MarkerArray

from mavts_msgs.msg import ControllerStatus, LoadState

T0_NS = 1_700_000_000_000_000_000
STEP_NS = 10_000_000


def sample_messages() -> list[tuple[str, str, object]]:
    """(topic, type, message) rows of several kinds: nested, arrays of messages, strings, constants, stamps."""
    rows: list[tuple[str, str, object]] = []
    for k in range(5):
        state = LoadState()
        state.header.stamp.sec, state.header.stamp.nanosec = 1_700_000_000 + k, 250 * k
        state.pose.position.z = -0.5 * k
        state.pose.orientation.w = 1.0
        rows.append(("/mavts/load/state", "mavts_msgs/msg/LoadState", state))
        markers = MarkerArray(markers=[Marker(ns="tube", id=i, type=Marker.SPHERE, text=f"m{i}") for i in range(k)])
        for i, marker in enumerate(markers.markers):
            marker.pose.position.x = float(i)
            marker.scale.x = 0.25
        rows.append(("/mavts/viz/markers", "visualization_msgs/msg/MarkerArray", markers))
        rows.append(("/chatter", "std_msgs/msg/String", String(data=f"hello {k}")))
    status = ControllerStatus(solve_time_s=0.004, mpc_solves=3)
    rows.append(("/mavts/controller/status", "mavts_msgs/msg/ControllerStatus", status))
    rows.append(("/pose", "geometry_msgs/msg/PoseStamped", PoseStamped()))
    return rows


def write_bag(directory: Path, rows: list[tuple[str, str, object]]) -> dict:
    latched = qos_record("keep_last", 1, "reliable", "transient_local")
    with BagWriter(directory) as writer:
        for k, (topic, type_name, message) in enumerate(rows):
            if topic not in writer.topics:
                offered = [latched] if topic == "/chatter" else [qos_record("keep_last", 1, "best_effort", "volatile")]
                writer.add_topic(topic, type_name, message_definition(type_name), offered)
            writer.write(topic, serialize_message(message), T0_NS + k * STEP_NS)
    return writer.metadata()


def test_bag_metadata_is_what_ros2_bag_info_reads(tmp_path: Path) -> None:
    rows = sample_messages()
    bag = tmp_path / "flight"
    write_bag(bag, rows)
    assert sorted(p.name for p in bag.iterdir()) == ["flight_0.mcap", "metadata.yaml"]
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap" and meta["ros_distro"] == "jazzy"
    assert meta["message_count"] == len(rows)
    assert meta["starting_time"]["nanoseconds_since_epoch"] == T0_NS
    assert meta["duration"]["nanoseconds"] == (len(rows) - 1) * STEP_NS
    assert meta["relative_file_paths"] == ["flight_0.mcap"]
    assert meta["files"][0]["path"] == "flight_0.mcap" and meta["files"][0]["message_count"] == len(rows)
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert counts == {"/mavts/load/state": 5, "/mavts/viz/markers": 5, "/chatter": 5,
                      "/mavts/controller/status": 1, "/pose": 1}
    chatter = next(t["topic_metadata"] for t in meta["topics_with_message_count"]
                   if t["topic_metadata"]["name"] == "/chatter")
    assert chatter["type"] == "std_msgs/msg/String" and chatter["serialization_format"] == "cdr"
    assert chatter["offered_qos_profiles"][0]["durability"] == "transient_local"
    assert chatter["offered_qos_profiles"][0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    info = read_info(bag)
    assert info.message_count == len(rows) and info.duration_ns == (len(rows) - 1) * STEP_NS


def test_rosbags_opens_the_directory_and_deserialises_every_message(tmp_path: Path) -> None:
    rows = sample_messages()
    bag = tmp_path / "flight"
    write_bag(bag, rows)
    with AnyReader([bag]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == {t: ty for t, ty, _ in rows}
        chatter = next(c for c in reader.connections if c.topic == "/chatter")
        assert chatter.ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"
        decoded = [(c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]
    assert [(topic, t) for topic, t, _ in decoded] == [(topic, T0_NS + k * STEP_NS)
                                                       for k, (topic, _, _) in enumerate(rows)]
    for (_, _, original), (_, _, copy) in zip(rows, decoded):
        if isinstance(original, MarkerArray):
            assert [(m.id, m.text, m.pose.position.x, m.type) for m in copy.markers] == \
                [(m.id, m.text, m.pose.position.x, m.type) for m in original.markers]
        elif isinstance(original, LoadState):
            assert (copy.header.stamp.sec, copy.header.stamp.nanosec, copy.pose.position.z) == \
                (original.header.stamp.sec, original.header.stamp.nanosec, original.pose.position.z)
        elif isinstance(original, String):
            assert copy.data == original.data
    # Our own readers: raw bytes as written, and the dynamic decoder.
    raw = list(iter_raw(bag, ["/chatter"]))
    assert [data for *_, data in raw] == [serialize_message(m) for t, _, m in rows if t == "/chatter"]
    texts = [m.data for topic, _, _, m in iter_decoded(bag, ["/chatter"])]
    assert texts == [f"hello {k}" for k in range(5)]


def test_writer_and_reader_refuse_bad_bags_by_name(tmp_path: Path) -> None:
    bag = tmp_path / "b"
    write_bag(bag, sample_messages()[:1])
    with pytest.raises(BagError, match="already exists"):
        BagWriter(bag)
    with pytest.raises(BagError, match="parent directory does not exist"):
        BagWriter(tmp_path / "no" / "bag")
    with BagWriter(tmp_path / "c") as writer:
        writer.add_topic("/x", "std_msgs/msg/String", message_definition("std_msgs/msg/String"))
        with pytest.raises(BagError, match="'/x' is already"):
            writer.add_topic("/x", "std_msgs/msg/String", message_definition("std_msgs/msg/String"))
        with pytest.raises(BagError, match="lacks deadline"):
            writer.add_topic("/y", "std_msgs/msg/String", "string data\n", [{"history": "keep_last", "depth": 1,
                                                                             "reliability": "reliable",
                                                                             "durability": "volatile"}])
    with pytest.raises(BagError, match="no metadata.yaml"):
        read_info(tmp_path)
    (bag / "b_0.mcap").unlink()
    with pytest.raises(BagError, match="listed files missing"):
        read_info(bag)

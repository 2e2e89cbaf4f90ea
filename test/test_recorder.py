"""The recorder node: message definitions, raw header stamps, and a bag that survives Ctrl-C."""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from ros_harness import client_node, ros_args, spin_until  # first: fails this module, saying why, where rclpy is missing
from mavts_bringup.bag import read_info
from mavts_bringup.msg_definitions import DEFINITION_SEPARATOR, header_stamp_ns, message_definition, starts_with_header
from mavts_controller.nodes.node_params import COMMAND_QOS, CONTROL_QOS, DIAGNOSTIC_QOS
from rclpy.serialization import serialize_message
from std_msgs.msg import String
from support.processes import interrupt, logged_process

from mavts_msgs.msg import FlightMode, LoadReference, LoadState

TIMEOUT_S = 20.0
STATES = 50


def prefixes(env: dict[str, str]) -> list[str]:
    return [p for p in env["AMENT_PREFIX_PATH"].split(os.pathsep) if p]


def test_definition_has_every_dependency_once(ros_env: dict[str, str]) -> None:
    text = message_definition("mavts_msgs/msg/ControllerStatus", prefixes(ros_env))
    deps = [line[len("MSG: "):] for line in text.splitlines() if line.startswith("MSG: ")]
    assert sorted(deps) == sorted(["std_msgs/Header", "builtin_interfaces/Time", "mavts_msgs/FlightMode",
                                   "mavts_msgs/ConstraintMargin"])
    assert text.count(DEFINITION_SEPARATOR) == len(deps)
    assert starts_with_header(text)  # constants before the header do not count as fields
    assert not starts_with_header(message_definition("mavts_msgs/msg/FlightMode", prefixes(ros_env)))
    with pytest.raises(FileNotFoundError, match="NoSuchMsg"):
        message_definition("mavts_msgs/msg/NoSuchMsg", prefixes(ros_env))
    # mcap-ros2's parser (what Foxglove-style readers use) accepts it.
    from mcap_ros2._dynamic import generate_dynamic
    assert "mavts_msgs/msg/ControllerStatus" in generate_dynamic("mavts_msgs/msg/ControllerStatus", text)


def test_header_stamp_read_from_raw_cdr() -> None:
    message = LoadState()
    message.header.stamp.sec, message.header.stamp.nanosec = 1_700_000_123, 456_789
    assert header_stamp_ns(serialize_message(message)) == 1_700_000_123 * 10**9 + 456_789
    assert header_stamp_ns(b"\x00\x01") is None


@pytest.mark.slow
def test_recorder_writes_a_valid_bag_after_sigint(ros_env: dict[str, str], tmp_path: Path) -> None:
    out = tmp_path / "rec"
    log_path = tmp_path / "recorder.log"
    command = [sys.executable, "-m", "mavts_bringup.nodes.recorder_node",
               *ros_args("/t", {"output_path": str(out), "rescan_period_s": "0.2"})]
    with client_node("recorder_test_client", int(ros_env["ROS_DOMAIN_ID"])) as (node, ex):
        state_pub = node.create_publisher(LoadState, "/t/load/state", CONTROL_QOS)
        ref_pub = node.create_publisher(LoadReference, "/t/reference", COMMAND_QOS)
        event_pub = node.create_publisher(String, "/t/decision/events", DIAGNOSTIC_QOS)
        other_pub = node.create_publisher(String, "/elsewhere/chatter", DIAGNOSTIC_QOS)
        reference = LoadReference(mode=FlightMode(mode=FlightMode.HOLD), sequence=7)
        ref_pub.publish(reference)  # latched: published before the recorder exists, it must still arrive
        with logged_process(command, ros_env, log_path) as process:
            def subscribed() -> bool:
                text = log_path.read_text()
                return all(f"recording /t/{t} " in text for t in ("load/state", "reference", "decision/events"))
            assert spin_until(ex, subscribed, TIMEOUT_S), log_path.read_text()
            publishers = (state_pub, ref_pub, event_pub)
            assert spin_until(ex, lambda: all(p.get_subscription_count() >= 1 for p in publishers), TIMEOUT_S), \
                "the recorder's subscriptions did not match the test's publishers"
            stamps = []
            for k in range(STATES):
                message = LoadState()
                message.header.stamp.sec, message.header.stamp.nanosec = 1_000 + k, 5_000 * k
                message.pose.position.x = float(k)
                message.pose.orientation.w = 1.0
                stamps.append(message.header.stamp.sec * 10**9 + message.header.stamp.nanosec)
                state_pub.publish(message)
                event_pub.publish(String(data=f"event {k}"))
                other_pub.publish(String(data="not recorded"))
                ex.spin_once(timeout_sec=0.01)
            spin_until(ex, lambda: False, 1.0)
            assert interrupt(process, TIMEOUT_S) == 0, log_path.read_text()

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    info = read_info(out)  # metadata.yaml written on Ctrl-C, listing the one MCAP file
    assert [f.name for f in info.files] == ["rec_0.mcap"]
    with open(info.files[0], "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, "no summary: the file was not finished"
        assert reader.get_header().profile == "ros2"
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        topics = {c.topic for c in summary.channels.values()}
        assert {"/t/load/state", "/t/reference", "/t/decision/events"} <= topics
        assert "/elsewhere/chatter" not in topics
        states, events, references = [], [], []
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            if channel.topic == "/t/load/state":
                states.append((message, decoded))
            elif channel.topic == "/t/decision/events":
                events.append(decoded.data)
            elif channel.topic == "/t/reference":
                references.append(decoded)
    # Best effort may lose a sample on a loaded machine, never invent or reorder one.
    assert len(states) >= STATES - 2
    xs = [d.pose.position.x for _, d in states]
    assert xs == sorted(xs) and set(xs) <= set(float(k) for k in range(STATES))
    for message, decoded in states:
        assert message.publish_time == stamps[int(decoded.pose.position.x)]  # header stamp
        assert message.log_time > 1.6e18  # receive time: wall clock now, not the fake 1970s stamp
    assert events == [f"event {k}" for k in range(STATES)]  # reliable: all, in order
    assert [r.sequence for r in references] == [7]
    counted = {t.name: t.message_count for t in info.topics}
    assert counted["/t/load/state"] == len(states) and counted["/t/decision/events"] == STATES
    assert counted["/t/reference"] == 1 and info.message_count == sum(counted.values())
    offered = {t.name: t.offered_qos for t in info.topics}
    assert offered["/t/reference"][0]["durability"] == "transient_local"
    assert offered["/t/load/state"][0]["reliability"] == "best_effort"
    # rosbags opens the directory and decodes every message (checking the recorded type hashes too).
    from rosbags.highlevel import AnyReader
    with AnyReader([out]) as reader:
        decoded = [reader.deserialize(raw, c.msgtype) for c, _t, raw in reader.messages()]
        assert all(c.digest.startswith("RIHS01_") for c in reader.connections)
    assert len(decoded) == info.message_count
    # A second recorder on the same directory refuses it by name instead of overwriting the bag.
    with logged_process(command, ros_env, tmp_path / "again.log") as process:
        assert process.wait(timeout=TIMEOUT_S) == 2
    assert "already exists" in (tmp_path / "again.log").read_text()

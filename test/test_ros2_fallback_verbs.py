"""The fallback ``ros2``'s service, param, node info and bag verbs against running nodes.

The decision node (``ros2 run mavts_controller decision`` in namespace ``/t``)
is the node under test for services, parameters and ``node info``; a talker
script publishes for the bag round trip (record, info, play into a
subscriber). Private ROS_DOMAIN_ID, loopback only, every wait bounded.
"""
from __future__ import annotations

import re
import signal
import subprocess
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml
from ros_harness import client_node, installed_executable, ros_args, spin_until  # first: fails, saying why, without rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from std_msgs.msg import String
from support.processes import logged_process, stop_process_group, wait_for
from test_ros2_fallback import CLI, CLI_TIMEOUT_S, publisher_script, ros2, start_script, with_fallback

# each verb against a running node or bag takes 5-30 s: out of the quick loop
pytestmark = pytest.mark.slow

NAMESPACE = "/t"
DECISION = f"{NAMESPACE}/decision"
TIMEOUT_S = 30.0
RECORDED_CHATTER = 12
PLAY_RATE = 2.0

TALKER = publisher_script("bag_test_talker", """\
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    from geometry_msgs.msg import PoseStamped
    """, """\
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    chatter = node.create_publisher(String, "/bag_chatter", reliable)
    pose = node.create_publisher(PoseStamped, "/bag_pose", 10)
    node.create_publisher(String, "/bag_latched", latched).publish(String(data="latched once"))
    count = [0]

    def tick():
        count[0] += 1
        chatter.publish(String(data=f"message {count[0]}"))
        m = PoseStamped()
        m.pose.position.x = float(count[0])
        pose.publish(m)

    node.create_timer(0.05, tick)
    """)


@pytest.fixture
def env(ros_env: dict[str, str]) -> dict[str, str]:
    return with_fallback(ros_env)


@pytest.fixture
def decision(env: dict[str, str], tmp_path: Path) -> Iterator[dict[str, str]]:
    """The decision node running in ``/t``, ready once its set_mode service answers."""
    command = [installed_executable(env, "mavts_controller", "decision"), *ros_args(NAMESPACE)]
    with logged_process(command, env, tmp_path / "decision.log"):
        with client_node("fallback_verbs_probe", int(env["ROS_DOMAIN_ID"])) as (node, executor):
            from mavts_msgs.srv import SetMode
            client = node.create_client(SetMode, f"{NAMESPACE}/set_mode")
            assert spin_until(executor, client.service_is_ready, TIMEOUT_S), (tmp_path / "decision.log").read_text()
        yield env


def ok(result: subprocess.CompletedProcess[str]) -> str:
    assert result.returncode == 0, (result.args, result.stdout, result.stderr)
    return result.stdout


def test_service_list_type_and_call(decision: dict[str, str]) -> None:
    listed = ok(ros2(decision, "service", "list", "-t")).splitlines()
    assert "/t/set_mode [mavts_msgs/srv/SetMode]" in listed
    assert "/t/decision/set_parameters [rcl_interfaces/srv/SetParameters]" in listed
    assert listed == sorted(listed) and not any("ros2cli" in line for line in listed)
    assert ok(ros2(decision, "service", "list", "-c")).strip() == str(len(listed))
    assert ok(ros2(decision, "service", "type", "/t/set_mode")) == "mavts_msgs/srv/SetMode\n"
    # IDLE -> FLIGHT is refused by the node: the call itself succeeds and prints the node's answer.
    refused = ok(ros2(decision, "service", "call", "/t/set_mode", "mavts_msgs/srv/SetMode", "{mode: {mode: 2}}"))
    assert "requester: making request: mavts_msgs.srv.SetMode_Request(mode=mavts_msgs.msg.FlightMode(mode=2))" \
        in refused
    assert re.search(r"response:\nmavts_msgs\.srv\.SetMode_Response\(success=False, reason='IDLE -> FLIGHT[^']*'",
                     refused), refused
    missing = ros2(decision, "service", "call", "/t/nothing", "mavts_msgs/srv/SetMode", "{}", "--timeout", "1")
    assert missing.returncode == 1 and "/t/nothing" in missing.stderr
    bad = ros2(decision, "service", "call", "/t/set_mode", "mavts_msgs/srv/SetMode", "{mode: {mode: 300}}")
    assert bad.returncode == 1 and "'mode.mode'" in bad.stderr and "uint8" in bad.stderr
    unknown = ros2(decision, "service", "type", "/t/nothing", "--spin-time", "0.2")
    assert unknown.returncode == 1 and "Unknown service '/t/nothing'" in unknown.stderr


def test_param_list_get_set_describe_dump_load(decision: dict[str, str], tmp_path: Path) -> None:
    names = ok(ros2(decision, "param", "list", DECISION)).splitlines()
    assert "  position_tolerance_m" in names and names == sorted(names)
    typed = ok(ros2(decision, "param", "list", DECISION, "--param-type", "--filter", "^joystick_ax"))
    assert typed.splitlines() == ["  joystick_axes (type: integer array)", "  joystick_axis_signs (type: double array)"]
    assert ok(ros2(decision, "param", "get", DECISION, "position_tolerance_m")) == "Double value is: 0.15\n"
    assert ok(ros2(decision, "param", "set", DECISION, "position_tolerance_m", "0.25")) == "Set parameter successful\n"
    assert ok(ros2(decision, "param", "get", DECISION, "position_tolerance_m", "--hide-type")) == "0.25\n"
    # Out of the declared range: the node refuses, says why, and keeps its value.
    refused = ros2(decision, "param", "set", DECISION, "position_tolerance_m", "50.0")
    assert refused.returncode == 1 and refused.stderr.startswith("Setting parameter failed: ")
    assert "10.0" in refused.stderr, refused.stderr
    assert ok(ros2(decision, "param", "get", DECISION, "position_tolerance_m", "--hide-type")) == "0.25\n"
    # A start-up only parameter: refused as such, the value kept.
    startup = ros2(decision, "param", "set", DECISION, "tilt_cos_min", "0.9")
    assert startup.returncode == 1 and "start-up only" in startup.stderr, startup.stderr
    unset = ros2(decision, "param", "get", DECISION, "no_such_parameter")
    assert unset.returncode == 1 and "Parameter not set." in unset.stderr

    described = ok(ros2(decision, "param", "describe", DECISION, "position_tolerance_m", "joystick_axes"))
    assert described.startswith(textwrap.dedent("""\
        Parameter name: position_tolerance_m
          Type: double
          Description: pose reached: position error (ends take-off and landing) [m]; can change at run time
          Constraints:
            Min value: 0.01
            Max value: 10.0
        Parameter name: joystick_axes
          Type: integer array
        """)), described

    dumped = yaml.safe_load(ok(ros2(decision, "param", "dump", DECISION)))
    parameters = dumped[DECISION]["ros__parameters"]
    assert parameters["position_tolerance_m"] == 0.25 and parameters["joystick_axes"] == [1, 0, 4, 3]
    # A parameter file in the dump's format loads; a changed value takes effect, a bad one is refused by name.
    good = tmp_path / "good.yaml"
    good.write_text(yaml.safe_dump({DECISION: {"ros__parameters": {"position_tolerance_m": 0.3}}}))
    assert ok(ros2(decision, "param", "load", DECISION, str(good))) == \
        "Set parameter position_tolerance_m successful\n"
    assert ok(ros2(decision, "param", "get", DECISION, "position_tolerance_m", "--hide-type")) == "0.3\n"
    wildcard = tmp_path / "wildcard.yaml"
    wildcard.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"landed_speed_m_s": 99.0}}}))
    bad = ros2(decision, "param", "load", DECISION, str(wildcard))
    assert bad.returncode == 1 and "Set parameter landed_speed_m_s failed" in bad.stderr
    absent = ros2(decision, "param", "get", "/t/nobody", "x", "--timeout", "1")
    assert absent.returncode == 1 and "Node not found: /t/nobody" in absent.stderr


def test_node_info_lists_the_interfaces(decision: dict[str, str]) -> None:
    text = ok(ros2(decision, "node", "info", DECISION))
    lines = text.splitlines()
    assert lines[0] == DECISION
    sections = [line.strip() for line in lines if not line.startswith("    ")][1:]
    assert sections == ["Subscribers:", "Publishers:", "Service Servers:", "Service Clients:", "Action Servers:",
                        "Action Clients:"]
    subscribers = lines[lines.index("  Subscribers:"):lines.index("  Publishers:")]
    assert "    /t/load/state: mavts_msgs/msg/LoadState" in subscribers
    assert "    /t/goal_pose: geometry_msgs/msg/PoseStamped" in subscribers
    assert "    /t/reference: mavts_msgs/msg/LoadReference" in lines
    assert "    /t/set_mode: mavts_msgs/srv/SetMode" in lines
    missing = ros2(decision, "node", "info", "/t/nobody", "--spin-time", "0.2")
    assert missing.returncode == 1 and "Unable to find node '/t/nobody'" in missing.stderr


def test_bag_record_info_and_play_round_trip(env: dict[str, str], tmp_path: Path) -> None:
    bag = tmp_path / "flight_bag"
    talker, _log = start_script(TALKER, [], env, tmp_path, "talker")
    try:
        record_log = tmp_path / "record.log"
        with logged_process([*CLI, "bag", "record", "/bag_chatter", "/bag_latched", "/bag_pose", "-o", str(bag)],
                            env, record_log) as recorder:
            wait_for(lambda: record_log.read_text().count("recording /bag_") >= 3, TIMEOUT_S,
                     "the recorder to subscribe to three topics", recorder, record_log)
            # The test hears RECORDED_CHATTER messages more after the recorder subscribed: so did the recorder.
            with client_node("bag_record_witness", int(env["ROS_DOMAIN_ID"])) as (node, executor):
                heard: list[str] = []
                node.create_subscription(String, "/bag_chatter", lambda m: heard.append(m.data),
                                         QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
                assert spin_until(executor, lambda: len(heard) >= RECORDED_CHATTER, TIMEOUT_S), heard
            recorder.send_signal(signal.SIGINT)
            assert recorder.wait(timeout=TIMEOUT_S) == 0, record_log.read_text()
    finally:
        stop_process_group(talker)
    assert "Traceback" not in record_log.read_text()

    with AnyReader([bag]) as reader:
        recorded = {c.topic: [] for c in reader.connections}
        for connection, t_ns, raw in reader.messages():
            recorded[connection.topic].append((t_ns, reader.deserialize(raw, connection.msgtype)))
    chatter = [m.data for _, m in recorded["/bag_chatter"]]
    assert len(chatter) >= 10 and [m.data for _, m in recorded["/bag_latched"]] == ["latched once"]
    numbers = [int(text.split()[1]) for text in chatter]
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers))), "reliable: none lost, in order"

    info = ok(ros2(env, "bag", "info", str(bag)))
    assert re.search(r"^Files: +flight_bag_0\.mcap$", info, re.M) and re.search(r"^Storage id: +mcap$", info, re.M)
    total = sum(len(rows) for rows in recorded.values())
    assert re.search(rf"^Messages: +{total}$", info, re.M), info
    for topic, type_name in (("/bag_chatter", "std_msgs/msg/String"), ("/bag_pose", "geometry_msgs/msg/PoseStamped")):
        assert f"Topic: {topic} | Type: {type_name} | Count: {len(recorded[topic])} | Serialization Format: cdr" \
            in info
    # Play two topics at twice the speed into a subscriber: same messages, same order, time scaled.
    with client_node("bag_play_listener", int(env["ROS_DOMAIN_ID"])) as (node, executor):
        got: list[tuple[float, str]] = []
        latched: list[str] = []
        node.create_subscription(String, "/bag_chatter", lambda m: got.append((time.monotonic(), m.data)),
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        node.create_subscription(String, "/bag_latched", lambda m: latched.append(m.data),
                                 QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        play = subprocess.Popen([*CLI, "bag", "play", str(bag), "--rate", str(PLAY_RATE), "--topics", "/bag_chatter",
                                 "/bag_latched"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            spin_until(executor, lambda: play.poll() is not None and len(got) >= len(chatter), CLI_TIMEOUT_S)
        finally:
            if play.poll() is None:
                play.kill()
            _out, err = play.communicate(timeout=CLI_TIMEOUT_S)
    assert play.returncode == 0, err
    assert [text for _, text in got] == chatter
    assert latched == ["latched once"]
    span_recorded_s = (recorded["/bag_chatter"][-1][0] - recorded["/bag_chatter"][0][0]) * 1e-9
    span_played_s = got[-1][0] - got[0][0]
    # Timing kept: not all at once (a floor only; a loaded machine may stretch it).
    assert span_played_s >= 0.8 * span_recorded_s / PLAY_RATE, (span_played_s, span_recorded_s)


def test_bag_play_loops_until_ctrl_c_with_the_recorded_qos(env: dict[str, str], tmp_path: Path) -> None:
    from mavts_bringup.bag import BagWriter, qos_record
    from mavts_bringup.msg_definitions import message_definition
    from rclpy.serialization import serialize_message

    bag = tmp_path / "latched_bag"
    with BagWriter(bag) as writer:
        writer.add_topic("/loop_latched", "std_msgs/msg/String", message_definition("std_msgs/msg/String"),
                         [qos_record("keep_last", 1, "reliable", "transient_local")])
        for k in range(3):
            writer.write("/loop_latched", serialize_message(String(data=f"loop {k}")), 1_000_000_000 + k * 50_000_000)
    with client_node("bag_loop_listener", int(env["ROS_DOMAIN_ID"])) as (node, executor):
        got: list[str] = []
        node.create_subscription(String, "/loop_latched", lambda m: got.append(m.data),
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        with logged_process([*CLI, "bag", "play", str(bag), "--loop"], env, tmp_path / "play.log") as play:
            assert spin_until(executor, lambda: len(got) >= 9, TIMEOUT_S), (got, (tmp_path / "play.log").read_text())
            offered = [p.qos_profile for p in node.get_publishers_info_by_topic("/loop_latched")]
            play.send_signal(signal.SIGINT)
            assert play.wait(timeout=TIMEOUT_S) == 0, (tmp_path / "play.log").read_text()
    assert got[:9] == [f"loop {k % 3}" for k in range(9)]
    assert [(q.reliability, q.durability) for q in offered] == [(ReliabilityPolicy.RELIABLE,
                                                                 DurabilityPolicy.TRANSIENT_LOCAL)]


def test_bag_usage_errors_name_what_is_wrong(env: dict[str, str], tmp_path: Path) -> None:
    nothing = ros2(env, "bag", "record", "-o", str(tmp_path / "x"))
    assert nothing.returncode == 1 and "--all" in nothing.stderr
    not_a_bag = ros2(env, "bag", "info", str(tmp_path))
    assert not_a_bag.returncode == 1 and "no metadata.yaml" in not_a_bag.stderr
    exists = ros2(env, "bag", "record", "-a", "-o", str(tmp_path))
    assert exists.returncode == 1 and "already exists" in exists.stderr

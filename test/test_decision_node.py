"""The decision node as a process: its contract over topics and the set_mode service."""
from __future__ import annotations

from pathlib import Path

import pytest
from ros_harness import node_under_test, ros_args, spin_until  # first: fails this module, saying why, where rclpy is missing
from geometry_msgs.msg import PoseStamped
from mavts_controller.nodes.node_params import COMMAND_QOS, CONTROL_QOS, DIAGNOSTIC_QOS, OPERATOR_QOS
from mavts_controller.so3 import quaternion_from_rotation
from std_msgs.msg import String
from support.paper import PAPER_GOAL_ROTATION
from support.processes import installed_executable, logged_process

from mavts_msgs.msg import FlightMode, LoadReference, LoadState
from mavts_msgs.srv import SetMode

TIMEOUT_S = 20.0


def load_state(z_m: float) -> LoadState:
    message = LoadState()
    message.header.frame_id = "world"
    message.pose.position.z = z_m
    w, x, y, z = quaternion_from_rotation(PAPER_GOAL_ROTATION)
    message.pose.orientation.w, message.pose.orientation.x = float(w), float(x)
    message.pose.orientation.y, message.pose.orientation.z = float(y), float(z)
    return message


def goal(x_m: float, y_m: float, z_m: float, q_wxyz: tuple[float, float, float, float]) -> PoseStamped:
    message = PoseStamped()
    message.header.frame_id = "world"
    message.pose.position.x, message.pose.position.y, message.pose.position.z = x_m, y_m, z_m
    (message.pose.orientation.w, message.pose.orientation.x,
     message.pose.orientation.y, message.pose.orientation.z) = q_wxyz
    return message


@pytest.mark.slow  # a decision node driven through its modes: ~8 s
def test_decision_refuses_bad_goals_and_illegal_transitions(ros_env: dict[str, str], tmp_path: Path) -> None:
    with node_under_test(ros_env, tmp_path, "mavts_controller", "decision", "/t",
                         {"obstacles": "[1.0, 0.0, 5.0, 1.5]"}) as (process, log, node, executor):
        references: list[LoadReference] = []
        events: list[str] = []
        node.create_subscription(LoadReference, "/t/reference", references.append, COMMAND_QOS)
        node.create_subscription(String, "/t/decision/events", lambda m: events.append(m.data), DIAGNOSTIC_QOS)
        state_pub = node.create_publisher(LoadState, "/t/load/state", CONTROL_QOS)
        goal_pub = node.create_publisher(PoseStamped, "/t/goal_pose", OPERATOR_QOS)
        client = node.create_client(SetMode, "/t/set_mode")
        assert spin_until(executor, client.service_is_ready, TIMEOUT_S), log.read_text()

        def call(mode: int) -> SetMode.Response:
            future = client.call_async(SetMode.Request(mode=FlightMode(mode=mode)))
            assert spin_until(executor, future.done, TIMEOUT_S)
            return future.result()

        assert spin_until(executor, lambda: (state_pub.publish(load_state(10.0)), bool(references))[1], TIMEOUT_S)
        assert references[-1].mode.mode == FlightMode.IDLE

        refused = call(FlightMode.FLIGHT)
        assert not refused.success and "IDLE -> FLIGHT is not allowed" in refused.reason
        assert refused.mode.mode == FlightMode.IDLE
        unknown = call(42)
        assert not unknown.success and "unknown mode 42" in unknown.reason

        taken = call(FlightMode.TAKEOFF)
        assert taken.success and taken.mode.mode == FlightMode.TAKEOFF

        w, x, y, z = (float(v) for v in quaternion_from_rotation(PAPER_GOAL_ROTATION))
        goal_pub.publish(goal(1.0, 0.0, 5.5, (w, x, y, z)))            # inside the obstacle
        goal_pub.publish(goal(0.0, 0.0, 0.0, (1.0, 0.0, 0.0, 0.0)))    # level: outside the tilt band
        goal_pub.publish(goal(float("nan"), 0.0, 0.0, (w, x, y, z)))   # NaN position
        goal_pub.publish(goal(0.0, 0.0, 0.0, (w, x, y, z)))            # the paper's goal: fine
        assert spin_until(executor, lambda: len([e for e in events if e.startswith("goal_pose")]) >= 4, TIMEOUT_S)
        goal_events = [e for e in events if e.startswith("goal_pose")]
        assert "REFUSED" in goal_events[0] and "obstacles[0]" in goal_events[0]
        assert "REFUSED" in goal_events[1] and "tilt band" in goal_events[1]
        assert "REFUSED" in goal_events[2] and "finite" in goal_events[2]
        assert "accepted" in goal_events[3]
        assert process.poll() is None, "a bad goal must not crash the node"

        # Reaching the take-off pose (2 m up) switches to FLIGHT with the accepted goal.
        def flying() -> bool:
            state_pub.publish(load_state(8.0))
            return bool(references) and references[-1].mode.mode == FlightMode.FLIGHT
        assert spin_until(executor, flying, TIMEOUT_S)
        target = references[-1].target_pose.position
        assert (target.x, target.y, target.z) == pytest.approx((0.0, 0.0, 0.0))


@pytest.mark.slow  # starts the node once per bad parameter: ~5 s
def test_out_of_range_parameter_is_refused_at_start(ros_env: dict[str, str], tmp_path: Path) -> None:
    command = [installed_executable(ros_env, "mavts_controller", "decision"),
               *ros_args(parameters={"tilt_cos_min": "1.5"})]
    with logged_process(command, ros_env, tmp_path / "decision.log") as process:
        code = process.wait(timeout=TIMEOUT_S)
    log = (tmp_path / "decision.log").read_text()
    assert code == 2, log
    assert "tilt_cos_min" in log

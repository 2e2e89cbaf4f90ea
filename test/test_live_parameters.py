"""Parameters on a running node: run-time ones are checked and applied, the rest refused as start-up only."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from ros_harness import node_under_test, spin_until  # first: fails this module, saying why, where rclpy is missing
from mavts_controller.nodes.decision_node import PARAMETERS
from mavts_controller.nodes.node_params import CONTROL_QOS, STARTUP_ONLY
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mavts_msgs.msg import LoadReference, LoadState

TIMEOUT_S = 20.0
REFERENCES_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)


def double(name: str, value: float) -> Parameter:
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))


def integers(name: str, values: list[int]) -> Parameter:
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_INTEGER_ARRAY,
                                                     integer_array_value=values))


def call(running, client, request):
    future = client.call_async(request)
    assert spin_until(running.executor, future.done, TIMEOUT_S), running.log_tail()
    return future.result()


def stamp_period_s(references: list[LoadReference], count: int) -> float:
    """Median interval between the stamps of the last ``count`` references [s] (the node's clock)."""
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in references[-count:]])
    return float(np.median(np.diff(stamps)))


@pytest.mark.slow  # a decision node taken through its parameter checks: ~7 s
def test_decision_applies_checks_and_refuses_parameter_changes(ros_env: dict[str, str], tmp_path: Path) -> None:
    specs = {spec.name: spec for spec in PARAMETERS}
    assert specs["publish_rate_hz"].runtime and not specs["tilt_cos_min"].runtime
    with node_under_test(ros_env, tmp_path, "mavts_controller", "decision", "/lp") as running:
        node = running.node
        references: list[LoadReference] = []
        node.create_subscription(LoadReference, "/lp/reference", references.append, REFERENCES_QOS)
        # A resting load: the decision takes its ground pose from it and publishes the IDLE reference.
        state_pub = node.create_publisher(LoadState, "/lp/load/state", CONTROL_QOS)
        resting = LoadState()
        resting.header.frame_id = "world"
        resting.pose.orientation.w = 1.0
        node.create_timer(0.05, lambda: state_pub.publish(resting))
        set_client = node.create_client(SetParameters, "/lp/decision/set_parameters")
        get_client = node.create_client(GetParameters, "/lp/decision/get_parameters")
        assert spin_until(running.executor, lambda: set_client.service_is_ready() and get_client.service_is_ready()
                          and len(references) >= 6, TIMEOUT_S), running.log_tail()
        assert abs(stamp_period_s(references, 5) - 0.1) < 0.05, "10 Hz by default"

        def set_one(parameter: Parameter):
            return call(running, set_client, SetParameters.Request(parameters=[parameter])).results[0]

        def value(name: str) -> ParameterValue:
            return call(running, get_client, GetParameters.Request(names=[name])).values[0]

        # A run-time parameter in range: applied, and the node's behaviour follows it.
        assert set_one(double("publish_rate_hz", 50.0)).successful
        assert value("publish_rate_hz").double_value == 50.0
        before = len(references)
        assert spin_until(running.executor, lambda: len(references) >= before + 30, TIMEOUT_S)
        assert abs(stamp_period_s(references, 20) - 0.02) < 0.01, "republished at the new rate"

        # Out of range: refused with the bound, the old value stays.
        refused = set_one(double("publish_rate_hz", 500.0))
        assert not refused.successful and "200" in refused.reason, refused.reason
        assert value("publish_rate_hz").double_value == 50.0

        # Two parameters that must agree: four joystick axes, refused with the reason.
        refused = set_one(integers("joystick_axes", [1, 0, 4]))
        assert not refused.successful and "4 entries" in refused.reason, refused.reason
        assert list(value("joystick_axes").integer_array_value) == [1, 0, 4, 3]

        # Start-up only: refused, saying so, the value unchanged.
        refused = set_one(double("tilt_cos_min", 0.9))
        assert not refused.successful and STARTUP_ONLY in refused.reason and "tilt_cos_min" in refused.reason
        assert value("tilt_cos_min").double_value == specs["tilt_cos_min"].default
        assert running.process.poll() is None, running.log_tail()

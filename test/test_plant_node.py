"""The plant node as a process: it publishes the load state at its rate and obeys commands."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from ros_harness import node_under_test, spin_until  # first: fails this module, saying why, where rclpy is missing
from mavts_controller.airframe import Airframe, build_system_model
from mavts_controller.nodes.node_params import CONTROL_QOS
from mavts_plant import plant_runtime

from mavts_msgs.msg import LoadState, VehicleSetpoint, VehicleSetpointArray, VehicleTelemetry, VehicleTelemetryArray

TIMEOUT_S = 60.0  # the first start may compile the plant step


def test_status_bits_match_the_message_constants() -> None:
    assert plant_runtime.STATUS_JOINT_LIMIT == VehicleTelemetry.STATUS_JOINT_LIMIT
    assert plant_runtime.STATUS_THRUST_SATURATED == VehicleTelemetry.STATUS_THRUST_SATURATED


@pytest.mark.slow
def test_plant_rests_then_climbs_on_command(ros_env: dict[str, str], tmp_path: Path,
                                            prototype_airframe: Airframe) -> None:
    with node_under_test(ros_env, tmp_path, "mavts_plant", "plant", "/p",
                         {"scenario": "hil_demo", "compile_plant": "false"}) as (process, log, node, executor):
        states: list[tuple[float, LoadState]] = []
        vehicles: list[VehicleTelemetryArray] = []
        node.create_subscription(LoadState, "/p/load/state", lambda m: states.append((time.monotonic(), m)), CONTROL_QOS)
        node.create_subscription(VehicleTelemetryArray, "/p/plant/vehicle_states", vehicles.append, CONTROL_QOS)
        commands = node.create_publisher(VehicleSetpointArray, "/p/plant/vehicle_commands", CONTROL_QOS)

        def send(thrust_n: float) -> None:
            message = VehicleSetpointArray()
            for vehicle_id in (1, 2, 3):
                setpoint = VehicleSetpoint(vehicle_id=vehicle_id, thrust_n=thrust_n)
                setpoint.attitude.w = 1.0
                message.setpoints.append(setpoint)
            commands.publish(message)

        def resting() -> bool:
            assert process.poll() is None, log.read_text()[-3000:]
            send(0.0)
            return len(states) > 100
        assert spin_until(executor, resting, TIMEOUT_S), log.read_text()[-3000:]
        assert process.poll() is None
        rest = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in states[-50:]])
        assert np.allclose(rest, 0.0, atol=1e-9), "idle motors: the load rests on the ground, still"
        times = np.array([t for t, _ in states[-100:]])
        rate_hz = (len(times) - 1) / (times[-1] - times[0])
        assert 60.0 < rate_hz < 140.0, f"load/state at {rate_hz:.1f} Hz, expected about 100"
        assert len(vehicles[-1].vehicles) == 3

        model = build_system_model(prototype_airframe)
        lift_thrust_n = 1.3 * model.m_t_kg * 9.81 / 3  # total lift 30 % above the weight: lift-off
        climb_started = len(states)
        def climbing() -> bool:
            send(lift_thrust_n)
            return len(states) > climb_started + 100
        assert spin_until(executor, climbing, TIMEOUT_S)
        assert states[-1][1].pose.position.z < -0.05, "commanded lift above weight must climb (z down)"

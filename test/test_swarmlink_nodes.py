"""swarmlink + vehicle_bridge composed (swarmlink_hil) as a process, over the virtual bus."""
from __future__ import annotations

import io
from pathlib import Path

import pytest
from ros_harness import node_under_test, spin_until  # first: fails this module, saying why, where rclpy is missing
from mavts_controller.nodes.node_params import COMMAND_QOS, CONTROL_QOS, DIAGNOSTIC_QOS
from mavts_swarmlink.tools.decode_cli import decode

from mavts_msgs.msg import (FlightMode, LinkHealthArray, LoadReference, VehicleSetpoint, VehicleSetpointArray,
                            VehicleTelemetry, VehicleTelemetryArray)

TIMEOUT_S = 20.0
VEHICLES = (1, 2, 3)


def tick(thrust_n: float, tick_number: int) -> VehicleSetpointArray:
    message = VehicleSetpointArray(tick=tick_number)
    for vehicle_id in VEHICLES:
        setpoint = VehicleSetpoint(vehicle_id=vehicle_id, thrust_n=thrust_n + vehicle_id)
        setpoint.attitude.w = 1.0
        setpoint.body_rate.z = 0.1 * vehicle_id
        message.setpoints.append(setpoint)
    return message


def plant_states() -> VehicleTelemetryArray:
    message = VehicleTelemetryArray()
    for vehicle_id in VEHICLES:
        vehicle = VehicleTelemetry(vehicle_id=vehicle_id, thrust_n=9.0, adaptive_estimate=0.25)
        vehicle.attitude.w = 1.0
        message.vehicles.append(vehicle)
    return message


def test_setpoints_cross_the_bus_and_silence_triggers_failsafe(ros_env: dict[str, str], tmp_path: Path) -> None:
    can_log = tmp_path / "can.log"
    parameters = {"can_log_path": str(can_log), "can_channel": "test_swarmlink_nodes"}
    with node_under_test(ros_env, tmp_path, "mavts_swarmlink", "swarmlink_hil", "/s",
                         parameters) as (process, log, node, executor):
        vehicle_commands: list[VehicleSetpointArray] = []
        telemetry: list[VehicleTelemetryArray] = []
        health: list[LinkHealthArray] = []
        node.create_subscription(VehicleSetpointArray, "/s/plant/vehicle_commands", vehicle_commands.append, CONTROL_QOS)
        node.create_subscription(VehicleTelemetryArray, "/s/vehicles/telemetry", telemetry.append, CONTROL_QOS)
        node.create_subscription(LinkHealthArray, "/s/swarmlink/link_health", health.append, DIAGNOSTIC_QOS)
        setpoints = node.create_publisher(VehicleSetpointArray, "/s/controller/setpoints", CONTROL_QOS)
        states = node.create_publisher(VehicleTelemetryArray, "/s/plant/vehicle_states", CONTROL_QOS)
        reference = node.create_publisher(LoadReference, "/s/reference", COMMAND_QOS)
        reference.publish(LoadReference(mode=FlightMode(mode=FlightMode.FLIGHT)))  # arms the vehicles
        count = {"tick": 0}

        def send(thrust_n: float) -> None:
            assert process.poll() is None, log.read_text()[-3000:]
            setpoints.publish(tick(thrust_n, count["tick"]))
            states.publish(plant_states())
            count["tick"] += 1

        def tracking() -> bool:
            send(10.0)
            last = vehicle_commands[-1].setpoints if vehicle_commands else []
            return len(last) == 3 and [s.thrust_n for s in last] == pytest.approx([11.0, 12.0, 13.0], abs=1e-2)
        assert spin_until(executor, tracking, TIMEOUT_S), log.read_text()[-3000:]
        assert vehicle_commands[-1].setpoints[2].body_rate.z == pytest.approx(0.3, abs=1e-3)
        assert spin_until(executor, lambda: bool(telemetry) and len(telemetry[-1].vehicles) == 3, TIMEOUT_S)
        assert telemetry[-1].vehicles[0].thrust_n == pytest.approx(9.0, abs=0.05)
        assert telemetry[-1].vehicles[0].adaptive_estimate == pytest.approx(0.25, abs=0.01)
        assert spin_until(executor, lambda: bool(health) and all(n.online for n in health[-1].nodes), TIMEOUT_S)

        # Thrust beyond T_m (33 N): refused by the load side, nothing goes on the bus.
        before = len(vehicle_commands)
        for _ in range(3):
            setpoints.publish(tick(40.0, count["tick"]))
            count["tick"] += 1
            executor.spin_once(timeout_sec=0.01)
        spin_until(executor, lambda: len(vehicle_commands) > before + 2, TIMEOUT_S)
        assert all(s.thrust_n < 33.0 for m in vehicle_commands[before:] for s in m.setpoints)

        # Silence: every vehicle falls back to its failsafe (reduced thrust, level) within the timeout.
        def failsafe() -> bool:
            states.publish(plant_states())
            return bool(telemetry) and all(v.status & VehicleTelemetry.STATUS_FAILSAFE for v in telemetry[-1].vehicles)
        assert spin_until(executor, failsafe, TIMEOUT_S)
        last = vehicle_commands[-1].setpoints
        assert all(s.thrust_n < t for s, t in zip(last, (11.0, 12.0, 13.0)))
        assert all(abs(s.attitude.w - 1.0) < 1e-3 for s in last)
    assert process.returncode is not None
    lines = can_log.read_text().splitlines()
    # Both directions, every frame labelled with the bus's channel (sent frames
    # once carried python-can's default "vcan0"), all of it decodable.
    assert all(line.split()[1] == "test_swarmlink_nodes" for line in lines), \
        [line for line in lines if "test_swarmlink_nodes" not in line][:3]
    sent, received = sum(line.endswith(" T") for line in lines), sum(line.endswith(" R") for line in lines)
    assert sent >= 8 and received >= 10, (sent, received)  # >= 2 ticks of 4 frames; telemetry + heartbeats
    counts = decode(can_log, io.StringIO(), quiet=True)
    assert counts["decoded"] == len(lines) and counts["incomplete_groups"] == 0, counts

"""The controller node as a process: setpoints at its rate, plans from the MPC worker, bad references refused."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from ros_harness import node_under_test, spin_until  # first: fails this module, saying why, where rclpy is missing
from mavts_controller.nodes.node_params import COMMAND_QOS, CONTROL_QOS, DIAGNOSTIC_QOS

from mavts_msgs.msg import (ControllerStatus, FlightMode, LoadReference, LoadState, NominalTrajectory,
                            VehicleSetpointArray, VehicleTelemetry, VehicleTelemetryArray)

START_TIMEOUT_S = 300.0  # a first start compiles the NMPC (cached afterwards)
TIMEOUT_S = 20.0
STATE_PERIOD_S = 0.01  # the load/state samples this test publishes


def resting_state(stamp) -> LoadState:
    """At rest on the ground, stamped now (the controller rejects a stale sample)."""
    message = LoadState()
    message.header.stamp = stamp
    message.header.frame_id = "world"
    message.pose.orientation.w = 1.0
    return message


def telemetry(status: int, n: int = 3) -> VehicleTelemetryArray:
    """Every vehicle level, reporting ``status`` (VehicleTelemetry.STATUS_* bits)."""
    message = VehicleTelemetryArray()
    message.header.frame_id = "world"
    for vehicle_id in range(1, n + 1):
        vehicle = VehicleTelemetry(vehicle_id=vehicle_id, status=status)
        vehicle.attitude.w = 1.0
        message.vehicles.append(vehicle)
    return message


def reference(mode: int, z_m: float, tilt_rad: float = 0.0) -> LoadReference:
    message = LoadReference(mode=FlightMode(mode=mode))
    message.header.frame_id = "world"
    message.target_pose.position.z = z_m
    message.target_pose.orientation.w = float(np.cos(tilt_rad / 2))
    message.target_pose.orientation.x = float(np.sin(tilt_rad / 2))
    return message


@pytest.mark.slow  # a take-off with the NMPC in the loop: about 15 s
def test_controller_contract(ros_env: dict[str, str], tmp_path: Path) -> None:
    with node_under_test(ros_env, tmp_path, "mavts_controller", "controller", "/c",
                         {"tilt_cos_min": "0.95", "tilt_cos_max": "1.0"}) as (process, log, node, executor):
        setpoints: list[tuple[float, VehicleSetpointArray]] = []
        status: list[ControllerStatus] = []
        nominal: list[NominalTrajectory] = []
        node.create_subscription(VehicleSetpointArray, "/c/controller/setpoints",
                                 lambda m: setpoints.append((time.monotonic(), m)), CONTROL_QOS)
        node.create_subscription(ControllerStatus, "/c/controller/status", status.append, DIAGNOSTIC_QOS)
        node.create_subscription(NominalTrajectory, "/c/controller/nominal", nominal.append, DIAGNOSTIC_QOS)
        state_pub = node.create_publisher(LoadState, "/c/load/state", CONTROL_QOS)
        reference_pub = node.create_publisher(LoadReference, "/c/reference", COMMAND_QOS)
        node.create_timer(STATE_PERIOD_S, lambda: state_pub.publish(resting_state(node.get_clock().now().to_msg())))

        def alive() -> bool:
            assert process.poll() is None, log.read_text()[-3000:]
            return bool(status)
        assert spin_until(executor, alive, START_TIMEOUT_S), log.read_text()[-3000:]
        # Load states but no reference yet: nothing goes out, not even motors-off (the load may be in
        # the air with the vehicles in their failsafe, as after a restart), and the status says why.
        def waiting_for_reference() -> bool:
            return sum("no reference yet" in m.fallback_reason for m in status) >= 3
        assert spin_until(executor, waiting_for_reference, TIMEOUT_S), [m.fallback_reason for m in status[-3:]]
        assert setpoints == [], f"{len(setpoints)} setpoint messages before any reference"
        reference_pub.publish(reference(FlightMode.IDLE, 0.0))
        assert spin_until(executor, lambda: len(setpoints) > 20, TIMEOUT_S)
        assert all(s.thrust_n == 0.0 for _, m in setpoints for s in m.setpoints), "IDLE: motors off"

        reference_pub.publish(reference(FlightMode.TAKEOFF, -2.0))
        assert spin_until(executor, lambda: len(nominal) >= 3, TIMEOUT_S), log.read_text()[-3000:]
        climbing = len(setpoints)
        assert spin_until(executor, lambda: len(setpoints) > climbing + 200, TIMEOUT_S)
        recent = setpoints[-200:]
        # One tick per load/state sample (100 Hz here): judged on the stamps of the samples the setpoints
        # came from, not on when they reached this process (a loaded machine delays delivery, not ticks).
        stamps = np.array([m.load_state_stamp.sec + m.load_state_stamp.nanosec * 1e-9 for _, m in recent])
        assert len(set(stamps)) == len(stamps), "a load/state sample gave more than one tick"
        period_s = float(np.median(np.diff(stamps)))
        assert 0.5 * STATE_PERIOD_S < period_s < 1.5 * STATE_PERIOD_S, f"ticks every {period_s * 1e3:.1f} ms"
        sums = [round(sum(s.thrust_n for s in m.setpoints), 2) for _, m in recent]
        assert all(total > 10.0 for total in sums), f"take-off commands thrust: {sums[:10]} ... {sums[-10:]}"
        assert [s.vehicle_id for s in recent[-1][1].setpoints] == [1, 2, 3]
        assert recent[-1][1].load_state_stamp is not None
        assert status[-1].mpc_solves >= 3 and status[-1].mode.mode == FlightMode.TAKEOFF
        assert len(nominal[-1].poses) == 8 and nominal[-1].tube.position_m > 0.0

        # Every vehicle in its failsafe (none tracks the setpoints): each plan starts from the measured state
        # again; once they report ARMED, one more does (the hand-back) and then the nominal runs on.
        telemetry_pub = node.create_publisher(VehicleTelemetryArray, "/c/vehicles/telemetry", CONTROL_QOS)
        failsafe = node.create_timer(0.04, lambda: telemetry_pub.publish(telemetry(VehicleTelemetry.STATUS_FAILSAFE)))
        started = status[-1].nominal_initialisations
        assert spin_until(executor, lambda: status[-1].nominal_initialisations >= started + 4, TIMEOUT_S), \
            f"{status[-1].nominal_initialisations - started} nominals from the measured state in failsafe"
        node.destroy_timer(failsafe)
        node.create_timer(0.04, lambda: telemetry_pub.publish(telemetry(VehicleTelemetry.STATUS_ARMED)))
        armed = len(status)
        assert spin_until(executor, lambda: len(status) > armed + 3, TIMEOUT_S)
        handed_back = status[-1].nominal_initialisations
        settled = len(status)
        assert spin_until(executor, lambda: len(status) > settled + 8, TIMEOUT_S)  # 0.8 s at 10 Hz: 8 samples
        assert status[-1].nominal_initialisations == handed_back, "the nominal restarted with the vehicles ARMED"

        # A goal outside the tilt band: refused by the NMPC, the take-off goal stays in force.
        reference_pub.publish(reference(FlightMode.FLIGHT, -2.0, tilt_rad=0.6))
        assert spin_until(executor, lambda: "reference refused" in log.read_text(), TIMEOUT_S), log.read_text()[-3000:]
        before = len(setpoints)
        assert spin_until(executor, lambda: len(setpoints) > before + 50, TIMEOUT_S)
        assert process.poll() is None
        target = nominal[-1].poses[-1].orientation
        assert abs(target.x) < 0.05, "the nominal still heads for the level take-off goal"

        reference_pub.publish(reference(FlightMode.IDLE, 0.0))
        def idle() -> bool:
            return bool(setpoints) and all(s.thrust_n == 0.0 for s in setpoints[-1][1].setpoints)
        assert spin_until(executor, idle, TIMEOUT_S)

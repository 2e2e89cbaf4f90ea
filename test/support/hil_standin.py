"""Stand-ins for the plant, controller and swarmlink nodes, for testing the HIL orchestration.

Usage: hil_standin.py plant|controller|swarmlink_hil [--ros-args ...]

* ``plant``: a kinematic load that tracks the decision's reference target
  (first order, time constant TRACK_TIME_CONSTANT_S, speed-limited), publishing
  ``load/state`` and ``plant/vehicle_states`` at 100 Hz (vehicles aligned with
  the load, each carrying a third of the weight).
* ``controller``: one ``controller/setpoints`` per load state (with its
  ``load_state_stamp``), ``controller/status`` and ``controller/nominal`` at 10 Hz.
* ``swarmlink_hil``: candump lines (TICK + 2 setpoint frames per vehicle) for
  every setpoint message into ``can_log_path``, ``swarmlink/link_health`` at
  2 Hz (every vehicle online), ``vehicles/telemetry`` at 25 Hz.

Not a model of anything: only the message flow the orchestrator, operator,
recorder and metrics have to handle.
"""
from __future__ import annotations

import sys
import time

import numpy as np
from geometry_msgs.msg import Pose
from mavts_controller.nodes.node_params import COMMAND_QOS, CONTROL_QOS, DIAGNOSTIC_QOS, run_nodes
from mavts_controller.so3 import exp_so3, log_so3, quaternion_from_rotation
from mavts_plant.scenario import load_scenario
from rclpy.node import Node

from mavts_msgs.msg import (ControllerStatus, LinkHealth, LinkHealthArray, LoadReference, LoadState, NominalTrajectory,
                            VehicleSetpoint, VehicleSetpointArray, VehicleTelemetry, VehicleTelemetryArray)

VEHICLES = 3
PERIOD_S = 0.01
TRACK_TIME_CONSTANT_S = 0.3
MAX_SPEED_M_S = 1.0
HOVER_THRUST_N = 12.0
TUBE_RADIUS_M = 0.3
NOMINAL_POINTS = 8


def set_quaternion(target, R: np.ndarray) -> None:
    w, x, y, z = (float(c) for c in quaternion_from_rotation(R))
    target.w, target.x, target.y, target.z = w, x, y, z


class StandIn(Node):
    def __init__(self, role: str) -> None:
        super().__init__(role)
        self.role = role
        for name, default in (("scenario", "hil_demo"), ("seed", 0), ("airframe", "prototype_3quad"),
                              ("can_log_path", ""), ("can_interface", "virtual"), ("can_channel", "x")):
            self.declare_parameter(name, default)
        realised = load_scenario(self.get_parameter("scenario").value).realise(self.get_parameter("seed").value)
        self.p = np.array(realised.initial_position_m, dtype=float)
        self.R = np.array(realised.initial_rotation, dtype=float)
        self.v = np.zeros(3)
        self.target: tuple[np.ndarray, np.ndarray] | None = None
        self.frames_ok = 0
        self.tick = 0
        if role == "plant":
            self.state_pub = self.create_publisher(LoadState, "load/state", CONTROL_QOS)
            self.vehicles_pub = self.create_publisher(VehicleTelemetryArray, "plant/vehicle_states", CONTROL_QOS)
            self.create_subscription(LoadReference, "reference", self.on_reference, COMMAND_QOS)
            self.create_timer(PERIOD_S, self.step_plant)
        elif role == "controller":
            self.setpoint_pub = self.create_publisher(VehicleSetpointArray, "controller/setpoints", CONTROL_QOS)
            self.status_pub = self.create_publisher(ControllerStatus, "controller/status", DIAGNOSTIC_QOS)
            self.nominal_pub = self.create_publisher(NominalTrajectory, "controller/nominal", DIAGNOSTIC_QOS)
            self.create_subscription(LoadState, "load/state", self.on_state, CONTROL_QOS)
            self.last_state: LoadState | None = None
            self.create_timer(0.1, self.publish_status)
        elif role == "swarmlink_hil":
            self.log = open(self.get_parameter("can_log_path").value, "w", buffering=1)
            self.health_pub = self.create_publisher(LinkHealthArray, "swarmlink/link_health", DIAGNOSTIC_QOS)
            self.telemetry_pub = self.create_publisher(VehicleTelemetryArray, "vehicles/telemetry", CONTROL_QOS)
            self.create_subscription(VehicleSetpointArray, "controller/setpoints", self.on_setpoints, CONTROL_QOS)
            self.create_timer(0.5, self.publish_health)
            self.create_timer(0.04, self.publish_telemetry)
        else:
            raise SystemExit(f"unknown role {role}")
        self.get_logger().info(f"{role} stand-in ready")

    # plant
    def on_reference(self, message: LoadReference) -> None:
        pose = message.target_pose
        q = pose.orientation
        from mavts_controller.so3 import rotation_from_quaternion
        self.target = (np.array([pose.position.x, pose.position.y, pose.position.z]),
                       rotation_from_quaternion(np.array([q.w, q.x, q.y, q.z])))

    def step_plant(self) -> None:
        if self.target is not None:
            goal_p, goal_R = self.target
            v = (goal_p - self.p) / TRACK_TIME_CONSTANT_S
            speed = np.linalg.norm(v)
            self.v = v if speed <= MAX_SPEED_M_S else v * MAX_SPEED_M_S / speed
            self.p = self.p + PERIOD_S * self.v
            self.R = self.R @ exp_so3(log_so3(self.R.T @ goal_R) * PERIOD_S / TRACK_TIME_CONSTANT_S)
        stamp = self.get_clock().now().to_msg()
        state = LoadState()
        state.header.stamp, state.header.frame_id = stamp, "world"
        state.pose.position.x, state.pose.position.y, state.pose.position.z = (float(c) for c in self.p)
        set_quaternion(state.pose.orientation, self.R)
        state.linear_velocity.x, state.linear_velocity.y, state.linear_velocity.z = (float(c) for c in self.v)
        self.state_pub.publish(state)
        self.vehicles_pub.publish(self.telemetry(stamp))

    def telemetry(self, stamp) -> VehicleTelemetryArray:
        array = VehicleTelemetryArray()
        array.header.stamp, array.header.frame_id = stamp, "world"
        for i in range(VEHICLES):
            vehicle = VehicleTelemetry(vehicle_id=i + 1, thrust_n=HOVER_THRUST_N, status=1)
            set_quaternion(vehicle.attitude, self.R)
            array.vehicles.append(vehicle)
        return array

    # controller
    def on_state(self, message: LoadState) -> None:
        self.last_state = message
        self.tick += 1
        array = VehicleSetpointArray(tick=self.tick)
        array.header.stamp, array.header.frame_id = self.get_clock().now().to_msg(), "world"
        array.load_state_stamp = message.header.stamp
        for i in range(VEHICLES):
            setpoint = VehicleSetpoint(vehicle_id=i + 1, thrust_n=HOVER_THRUST_N)
            setpoint.attitude = message.pose.orientation
            array.setpoints.append(setpoint)
        self.setpoint_pub.publish(array)

    def publish_status(self) -> None:
        stamp = self.get_clock().now().to_msg()
        status = ControllerStatus(solver_status="Solve_Succeeded", solve_success=True, solve_time_s=0.004,
                                  mpc_solves=self.tick // 10, allocation_feasible=True)
        status.header.stamp = stamp
        self.status_pub.publish(status)
        if self.last_state is not None:
            nominal = NominalTrajectory(sample_time_s=0.1)
            nominal.header.stamp, nominal.header.frame_id = stamp, "world"
            nominal.poses = [Pose(position=self.last_state.pose.position, orientation=self.last_state.pose.orientation)
                             for _ in range(NOMINAL_POINTS)]
            nominal.tube.position_m = TUBE_RADIUS_M
            self.nominal_pub.publish(nominal)

    # swarmlink
    def on_setpoints(self, message: VehicleSetpointArray) -> None:
        now = time.time()
        self.log.write(f"({now:.6f}) hil 02F#{self.tick % 256:02X}000000\n")
        for i in range(VEHICLES):
            self.log.write(f"({now:.6f}) hil {0x30 + i + 1:03X}#0000000000000000\n")
            self.log.write(f"({now:.6f}) hil {0x40 + i + 1:03X}#0000000000000000\n")
        self.tick += 1
        self.frames_ok += 1

    def publish_health(self) -> None:
        array = LinkHealthArray()
        array.header.stamp = self.get_clock().now().to_msg()
        for node_id in range(VEHICLES + 1):
            array.nodes.append(LinkHealth(node_id=node_id, online=True, frames_ok=self.frames_ok))
        self.health_pub.publish(array)

    def publish_telemetry(self) -> None:
        array = VehicleTelemetryArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.vehicles = [VehicleTelemetry(vehicle_id=i + 1, thrust_n=HOVER_THRUST_N, status=1)
                          for i in range(VEHICLES)]
        for vehicle in array.vehicles:
            vehicle.attitude.w = 1.0
        self.telemetry_pub.publish(array)


def main() -> int:
    role = sys.argv[1]
    return run_nodes([lambda: StandIn(role)], role, sys.argv[2:])


if __name__ == "__main__":
    sys.exit(main())

"""The one place where mavts_msgs / geometry_msgs meet the core types.

Messages carry quaternions (w, x, y, z as geometry_msgs/Quaternion) where the
core uses rotation matrices; frames are unchanged by every function here:
world {E} z down, load {F_l}, vehicle bodies {O_i} (see mavts_msgs comments).
A message that cannot become a core type (NaN, non-unit quaternion, ...)
raises ValueError naming the field, so a node can drop it and count it.
"""
from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, Quaternion, Vector3, Wrench

from mavts_controller.algorithm_output import ControlDiagnostics
from mavts_controller.decision import FlightMode as CoreFlightMode
from mavts_controller.decision import rotation_from_goal_quaternion
from mavts_controller.mpc.model import unpack_state
from mavts_controller.so3 import project_to_so3, quaternion_from_rotation, rotation_from_quaternion
from mavts_controller.state import LoadReference, LoadState, VehicleCommand, VehicleState
from mavts_controller.state_check import LoadStateCheck
from mavts_controller.tube import TubeRadii
from mavts_msgs.msg import (ConstraintMargin, ControllerStatus, FlightMode, NominalTrajectory, VehicleSetpoint,
                            VehicleSetpointArray, VehicleTelemetry, VehicleTelemetryArray)
from mavts_msgs.msg import LoadReference as LoadReferenceMsg
from mavts_msgs.msg import LoadState as LoadStateMsg
from mavts_msgs.msg import TubeRadii as TubeRadiiMsg

# ControllerStatus.fallback of each fallback name of the NMPC (nmpc_types.FALLBACKS).
FALLBACK_CODES = {"none": ControllerStatus.FALLBACK_NONE, "shifted_previous": ControllerStatus.FALLBACK_SHIFTED,
                  "terminal_controller": ControllerStatus.FALLBACK_TERMINAL, "hold": ControllerStatus.FALLBACK_HOLD}

WORLD_FRAME_ID = "world"


def vector3(values: Sequence[float]) -> Vector3:
    return Vector3(x=float(values[0]), y=float(values[1]), z=float(values[2]))


def point(values: Sequence[float]) -> Point:
    return Point(x=float(values[0]), y=float(values[1]), z=float(values[2]))


def array3(message: Vector3 | Point) -> np.ndarray:
    return np.array([message.x, message.y, message.z], dtype=float)


def quaternion(rotation: np.ndarray) -> Quaternion:
    w, x, y, z = quaternion_from_rotation(rotation)
    return Quaternion(w=float(w), x=float(x), y=float(y), z=float(z))


def rotation(message: Quaternion, field: str = "orientation") -> np.ndarray:
    try:
        return rotation_from_goal_quaternion((message.w, message.x, message.y, message.z))
    except ValueError as error:
        raise ValueError(f"{field}: {error}") from error


def pose(position_m: Sequence[float], rotation_matrix: np.ndarray) -> Pose:
    return Pose(position=point(position_m), orientation=quaternion(rotation_matrix))


def seconds_to_time(t_s: float) -> Time:
    sec = int(np.floor(t_s))
    return Time(sec=sec, nanosec=int(round((t_s - sec) * 1e9)) % 1_000_000_000)


def time_to_seconds(stamp: Time) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


# ----------------------------------------------------------------- load state
def load_state_to_msg(state: LoadState, stamp: Time, load_com_position_m: Sequence[float] | None = None) -> LoadStateMsg:
    message = LoadStateMsg()
    message.header.stamp = stamp
    message.header.frame_id = WORLD_FRAME_ID
    message.pose = pose(state.position_m, state.rotation)
    message.linear_velocity = vector3(state.velocity_m_s)
    message.angular_velocity = vector3(state.angular_velocity_rad_s)
    message.load_com_position = point(state.position_m if load_com_position_m is None else load_com_position_m)
    return message


def load_sample_from_msg(message: LoadStateMsg) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """(p0 [m], R0, v0 [m/s], omega0 [rad/s], stamp [s]) of a load/state message, refusing nothing.

    For :class:`mavts_controller.state_check.LoadStateCheck`: a non-finite orientation gives a NaN
    matrix, a non-unit one the matrix of the quaternion as it is (|q|² times a rotation), which the
    check rejects as ``not_rotation``.
    """
    o = message.pose.orientation
    q = np.array([o.w, o.x, o.y, o.z], dtype=float)
    norm = float(np.linalg.norm(q))
    if not np.isfinite(norm):
        R = np.full((3, 3), np.nan)
    elif norm == 0.0:
        R = np.zeros((3, 3))
    else:
        R = rotation_from_quaternion(q) * norm * norm
    return (array3(message.pose.position), R, array3(message.linear_velocity), array3(message.angular_velocity),
            time_to_seconds(message.header.stamp))


def load_state_from_msg(message: LoadStateMsg) -> LoadState:
    return LoadState(position_m=array3(message.pose.position),
                     rotation=rotation(message.pose.orientation, "pose.orientation"),
                     velocity_m_s=array3(message.linear_velocity),
                     angular_velocity_rad_s=array3(message.angular_velocity))


# ------------------------------------------------------------------ reference
def reference_to_msg(reference: LoadReference, mode: CoreFlightMode, stamp: Time, sequence: int,
                     vehicle_yaw_rad: float = 0.0) -> LoadReferenceMsg:
    message = LoadReferenceMsg()
    message.header.stamp = stamp
    message.header.frame_id = WORLD_FRAME_ID
    message.target_pose = pose(reference.position_m, reference.rotation)
    message.mode = FlightMode(mode=int(mode))
    message.vehicle_yaw_rad = float(vehicle_yaw_rad)
    message.sequence = int(sequence)
    return message


def reference_from_msg(message: LoadReferenceMsg) -> tuple[LoadReference, CoreFlightMode]:
    try:
        mode = CoreFlightMode(int(message.mode.mode))
    except ValueError as error:
        raise ValueError(f"mode.mode: unknown flight mode {message.mode.mode}") from error
    reference = LoadReference(position_m=array3(message.target_pose.position),
                              rotation=rotation(message.target_pose.orientation, "target_pose.orientation"),
                              mode=mode.reference_mode)
    return reference, mode


# ------------------------------------------------------------------ setpoints
def setpoints_to_msg(commands: Sequence[VehicleCommand], tick: int, stamp: Time,
                     load_state_stamp: Time) -> VehicleSetpointArray:
    message = VehicleSetpointArray()
    message.header.stamp = stamp
    message.header.frame_id = WORLD_FRAME_ID
    message.tick = int(tick) & 0xFFFFFFFF
    message.load_state_stamp = load_state_stamp
    for index, command in enumerate(commands):
        message.setpoints.append(VehicleSetpoint(
            vehicle_id=index + 1, attitude=quaternion(command.rotation_cmd),
            body_rate=vector3(command.body_rate_cmd_rad_s), thrust_n=float(command.thrust_N)))
    return message


def setpoints_from_msg(message: VehicleSetpointArray) -> list[tuple[int, VehicleCommand]]:
    commands = []
    for index, setpoint in enumerate(message.setpoints):
        field = f"setpoints[{index}]"
        commands.append((int(setpoint.vehicle_id), VehicleCommand(
            rotation_cmd=rotation(setpoint.attitude, f"{field}.attitude"),
            body_rate_cmd_rad_s=array3(setpoint.body_rate), thrust_N=float(setpoint.thrust_n))))
    return commands


# ------------------------------------------------------------------ telemetry
def telemetry_to_msg(states: Iterable[VehicleState], stamp: Time, status_flags: Sequence[int] | None = None,
                     adaptive_estimates: Sequence[float] | None = None) -> VehicleTelemetryArray:
    message = VehicleTelemetryArray()
    message.header.stamp = stamp
    message.header.frame_id = WORLD_FRAME_ID
    for index, state in enumerate(states):
        message.vehicles.append(VehicleTelemetry(
            vehicle_id=index + 1, attitude=quaternion(state.rotation), body_rate=vector3(state.angular_velocity_rad_s),
            thrust_n=float(state.thrust_N), status=int(status_flags[index]) if status_flags else 0,
            adaptive_estimate=float(adaptive_estimates[index]) if adaptive_estimates else 0.0))
    return message


def telemetry_from_msg(message: VehicleTelemetryArray) -> dict[int, VehicleState]:
    states = {}
    for index, vehicle in enumerate(message.vehicles):
        states[int(vehicle.vehicle_id)] = VehicleState(
            rotation=rotation(vehicle.attitude, f"vehicles[{index}].attitude"),
            angular_velocity_rad_s=array3(vehicle.body_rate), thrust_N=max(0.0, float(vehicle.thrust_n)))
    return states


def every_vehicle_in_failsafe(message: VehicleTelemetryArray, n: int) -> bool:
    """Whether the message reports all ``n`` vehicles with ``STATUS_FAILSAFE``: none tracks the setpoints."""
    failsafe = {int(v.vehicle_id) for v in message.vehicles if v.status & VehicleTelemetry.STATUS_FAILSAFE}
    return failsafe >= set(range(1, n + 1))


def tube_to_msg(tube: TubeRadii) -> TubeRadiiMsg:
    return TubeRadiiMsg(attitude_error=float(tube.attitude_error),
                        angular_velocity_rad_s=float(tube.angular_velocity_rad_s),
                        position_m=float(tube.position_m), velocity_m_s=float(tube.velocity_m_s),
                        force_n=float(tube.force_N), torque_nm=float(tube.torque_Nm))


def nominal_to_msg(t_k_stamp: Time, sample_s: float, states: np.ndarray, inputs: np.ndarray,
                   tube: TubeRadii) -> NominalTrajectory:
    """The plan's knots (layout of ``nmpc_model``) and input wrenches, with the tube."""
    message = NominalTrajectory(sample_time_s=float(sample_s), tube=tube_to_msg(tube))
    message.header.stamp = t_k_stamp
    message.header.frame_id = WORLD_FRAME_ID
    for x in states:
        p, R, v, w = unpack_state(np.asarray(x))
        message.poses.append(pose(p, project_to_so3(R)))
        message.linear_velocities.append(vector3(v))
        message.angular_velocities.append(vector3(w))
    for u in inputs:
        message.wrenches.append(Wrench(force=vector3(u[:3]), torque=vector3(u[3:6])))
    return message


def _margin(name: str, value: float, unit: str) -> ConstraintMargin:
    return ConstraintMargin(name=name, margin=float(value), unit=unit, violated=bool(value < 0.0))


def status_to_msg(stamp: Time, mode: CoreFlightMode, diagnostics: ControlDiagnostics | None, fallback: str,
                  fallback_reason: str, solves: int, failures: int, feedback_time_s: float,
                  state_check: LoadStateCheck | None = None, state_rejection_reason: str = "",
                  worker_restarts: int = 0) -> ControllerStatus:
    message = ControllerStatus(mode=FlightMode(mode=int(mode)), fallback=FALLBACK_CODES.get(fallback, 0),
                               fallback_reason=fallback_reason, mpc_solves=int(solves), mpc_failures=int(failures),
                               feedback_time_s=float(feedback_time_s), mpc_worker_restarts=int(worker_restarts),
                               state_rejection_reason=state_rejection_reason)
    message.header.stamp = stamp
    if state_check is not None:
        message.state_rejections = int(state_check.rejected_total)
        message.state_rejections_in_row = int(state_check.consecutive_rejections)
    if diagnostics is None:
        return message
    d = diagnostics
    message.inside_tube = bool(d.inside_tube)
    message.position_tube_ratio = float(d.position_tube_ratio)
    message.attitude_tube_ratio = float(d.attitude_tube_ratio)
    message.guarantees_lost = list(d.guarantees_lost)
    message.solver_status = str(d.mpc_status)
    message.solve_success = bool(d.mpc_success)
    message.solve_time_s = float(d.mpc_solve_time_s)
    message.iterations = int(d.mpc_iterations)
    message.allocation_feasible = bool(d.allocation_feasible)
    message.margins = [
        _margin("obstacle_clearance", d.obstacle_clearance_m, "m"),
        _margin("nominal_obstacle_clearance", d.nominal_obstacle_clearance_m, "m"),
        _margin("load_tilt", d.tilt_margin, "1"),
        _margin("angular_rate", d.rate_margin_rad_s, "rad/s"),
        _margin("input_force_horizontal", d.wrench_margin_h_N, "N"),
        _margin("input_force_vertical", d.wrench_margin_z_N, "N"),
        _margin("input_torque", d.wrench_margin_tau_Nm, "N m"),
    ]
    return message

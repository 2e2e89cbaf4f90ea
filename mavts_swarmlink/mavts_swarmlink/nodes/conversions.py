"""The one place where mavts_msgs meet the Swarmlink core types.

Quaternions are (w, x, y, z) of body {O_i} -> world {E}; rates in the body
frame [rad/s]; thrust [N]. Field-by-field, no unit or frame changes.
"""
from __future__ import annotations

from typing import Iterable

import can
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion, Vector3

from mavts_msgs.msg import (CanFrame, LinkHealth, LinkHealthArray, VehicleSetpoint, VehicleSetpointArray,
                            VehicleTelemetry, VehicleTelemetryArray)
from mavts_swarmlink.frames import Setpoint, Telemetry
from mavts_swarmlink.load_link import VehicleLinkHealth
from mavts_swarmlink.reasons import Reason
from mavts_swarmlink.vehicle_endpoint import VehicleReport

WORLD_FRAME_ID = "world"


def _quaternion(q_wxyz: tuple[float, float, float, float]) -> Quaternion:
    return Quaternion(w=float(q_wxyz[0]), x=float(q_wxyz[1]), y=float(q_wxyz[2]), z=float(q_wxyz[3]))


def _wxyz(q: Quaternion) -> tuple[float, float, float, float]:
    return (float(q.w), float(q.x), float(q.y), float(q.z))


def _xyz(v: Vector3) -> tuple[float, float, float]:
    return (float(v.x), float(v.y), float(v.z))


def setpoints_from_msg(message: VehicleSetpointArray) -> list[Setpoint]:
    """Setpoints of one control tick (validated by the codec when encoded)."""
    return [Setpoint(int(s.vehicle_id), _wxyz(s.attitude), _xyz(s.body_rate), float(s.thrust_n))
            for s in message.setpoints]


def setpoint_to_msg(vehicle_id: int, setpoint: Setpoint | None) -> VehicleSetpoint:
    """What a vehicle's flight controller tracks; None (motors off) is zero thrust, level."""
    if setpoint is None:
        return VehicleSetpoint(vehicle_id=int(vehicle_id), attitude=Quaternion(w=1.0), thrust_n=0.0)
    return VehicleSetpoint(vehicle_id=int(vehicle_id), attitude=_quaternion(setpoint.quaternion_wxyz),
                           body_rate=Vector3(x=setpoint.body_rate_rad_s[0], y=setpoint.body_rate_rad_s[1],
                                             z=setpoint.body_rate_rad_s[2]),
                           thrust_n=float(setpoint.thrust_n))


def telemetry_to_msg(samples: Iterable[Telemetry], stamp: Time) -> VehicleTelemetryArray:
    message = VehicleTelemetryArray()
    message.header.stamp = stamp
    message.header.frame_id = WORLD_FRAME_ID
    for sample in sorted(samples, key=lambda s: s.vehicle_id):
        message.vehicles.append(VehicleTelemetry(
            vehicle_id=sample.vehicle_id, attitude=_quaternion(sample.quaternion_wxyz),
            body_rate=Vector3(x=sample.body_rate_rad_s[0], y=sample.body_rate_rad_s[1], z=sample.body_rate_rad_s[2]),
            thrust_n=float(sample.thrust_n), status=int(sample.status), adaptive_estimate=float(sample.b_a_hat)))
    return message


def reports_from_msg(message: VehicleTelemetryArray) -> dict[int, VehicleReport]:
    """Plant vehicle states as each vehicle's flight controller would report them."""
    return {int(v.vehicle_id): VehicleReport(
        quaternion_wxyz=_wxyz(v.attitude), body_rate_rad_s=_xyz(v.body_rate), thrust_n=max(0.0, float(v.thrust_n)),
        b_a_hat=float(v.adaptive_estimate),
        thrust_saturated=bool(v.status & VehicleTelemetry.STATUS_THRUST_SATURATED),
        joint_limit=bool(v.status & VehicleTelemetry.STATUS_JOINT_LIMIT)) for v in message.vehicles}


BUS_NODE_ID = 255
"""node_id of the whole-bus counters in LinkHealthArray.bus."""


def _counter(counters, reason: Reason) -> int:
    return int(counters.get(reason.value, 0))


def _counters_to_msg(entry: LinkHealth, counters) -> LinkHealth:
    entry.frames_ok = _counter(counters, Reason.DECODED)
    entry.frames_corrupt = _counter(counters, Reason.CORRUPT)
    entry.frames_out_of_range = _counter(counters, Reason.OUT_OF_RANGE)
    entry.frames_duplicate = _counter(counters, Reason.DUPLICATE)
    entry.frames_out_of_order = _counter(counters, Reason.OUT_OF_ORDER)
    entry.frames_stale = _counter(counters, Reason.STALE)
    entry.frames_unknown_id = _counter(counters, Reason.UNKNOWN_ID)
    entry.frames_wrong_length = _counter(counters, Reason.WRONG_LENGTH)
    return entry


def link_health_to_msg(vehicles: Iterable[VehicleLinkHealth], bus_counters, stamp: Time, to_time,
                       channel: str, bus_online: bool = True, tx_errors: int = 0,
                       bus_reopens: int = 0) -> LinkHealthArray:
    """``to_time`` turns the link's clock (monotonic seconds) into a ROS Time.

    ``bus_online``, ``tx_errors`` and ``bus_reopens`` go into the ``bus`` entry (node_id 255).
    """
    message = LinkHealthArray()
    message.header.stamp = stamp
    message.header.frame_id = channel
    message.bus = _counters_to_msg(LinkHealth(node_id=BUS_NODE_ID, online=bool(bus_online),
                                              tx_errors=int(tx_errors), bus_reopens=int(bus_reopens)), bus_counters)
    for health in vehicles:
        heartbeat = health.heartbeat
        entry = LinkHealth(node_id=health.vehicle_id, online=health.online,
                           uptime_s=float(heartbeat.uptime_s) if heartbeat else 0.0,
                           health=int(heartbeat.health) if heartbeat else LinkHealth.HEALTH_WARNING,
                           node_mode=int(heartbeat.mode) if heartbeat else 0)
        _counters_to_msg(entry, health.counters)
        if health.last_seen_s is not None:
            entry.last_seen = to_time(health.last_seen_s)
        message.nodes.append(entry)
    return message


def can_frame_to_msg(frame: can.Message, is_rx: bool, stamp: Time, channel: str) -> CanFrame:
    message = CanFrame(id=int(frame.arbitration_id), is_extended=bool(frame.is_extended_id),
                       is_remote=bool(frame.is_remote_frame), is_error=bool(frame.is_error_frame),
                       is_fd=bool(frame.is_fd), is_rx=is_rx, dlc=int(frame.dlc), data=bytes(frame.data))
    message.header.stamp = stamp
    message.header.frame_id = channel
    return message

"""Typed Swarmlink payloads and their frames.

The dataclasses here are what endpoints exchange with their host (a ROS
node, the plant, a test); the functions turn them into frames with
:class:`~mavts_swarmlink.codec.FrameCodec` and check the semantic bounds the
DBC cannot express (unit quaternion, thrust ≤ T_m). Quaternions are
``(w, x, y, z)`` of the rotation body {O_i} -> world {E}.
"""
from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import Sequence

from mavts_swarmlink.codec import FrameCodec
from mavts_swarmlink.protocol import (BROADCAST_NODE_ID, COUNTER_MODULO, DEFAULT_MAX_THRUST_N, MAX_VEHICLE_ID,
                                      MIN_VEHICLE_ID, QUATERNION_DECODE_TOLERANCE, QUATERNION_NORM_TOLERANCE,
                                      STATUS_FLAG_SIGNALS, THRUST_FULL_SCALE_N, THRUST_SCALE_N, FlightMode, Health,
                                      Kind, NodeMode, StatusFlag)
from mavts_swarmlink.reasons import Reason, RejectedFrame

Quaternion = tuple[float, float, float, float]
Vector3 = tuple[float, float, float]
Frame = tuple[int, bytes]
"""(arbitration id, data bytes) of one classic CAN frame."""


@dataclass(frozen=True)
class Setpoint:
    """One vehicle's command of one control tick (paper (45), (46))."""

    vehicle_id: int
    quaternion_wxyz: Quaternion
    """Commanded attitude R̄_i as a unit quaternion, body {O_i} -> world {E}."""
    body_rate_rad_s: Vector3
    """Desired body rate ω̄_i [rad/s; body frame {O_i}]."""
    thrust_n: float
    """Thrust magnitude T_i ∈ [0, T_m] [N], along −R_i e3."""


@dataclass(frozen=True)
class Telemetry:
    """One vehicle's state report (three frames, delivered whole)."""

    vehicle_id: int
    quaternion_wxyz: Quaternion
    """Attitude R_i, body {O_i} -> world {E}."""
    body_rate_rad_s: Vector3
    """Body rate ω_i [rad/s; body frame {O_i}]."""
    thrust_n: float
    """Actual thrust magnitude T_i [N]."""
    status: StatusFlag
    flight_mode: FlightMode
    """Last flight mode commanded to the vehicle (acknowledges COMMAND)."""
    b_a_hat: float
    """Adaptive estimate b_a* of the attitude controller, law (26) [rad/s²]."""
    setpoint_tick: int
    """Tick of the setpoint the vehicle applies (16-bit, wraps)."""


@dataclass(frozen=True)
class Heartbeat:
    """Heartbeat of one node (load computer: node 0)."""

    node_id: int
    health: Health
    mode: NodeMode
    uptime_s: int
    """Whole seconds since the node started."""


@dataclass(frozen=True)
class Command:
    """Arm/disarm and flight mode for one vehicle or all (target 15)."""

    target: int
    arm: bool
    flight_mode: FlightMode


@dataclass(frozen=True)
class EStop:
    """Emergency stop for one vehicle or all (target 15); latched."""

    target: int
    code: int = 0


def check_vehicle_id(vehicle_id: int, allow_broadcast: bool = False) -> int:
    """``vehicle_id`` as an int (numpy integers too); ValueError outside 1..14 (or 15 = all)."""
    try:
        index = operator.index(vehicle_id) if not isinstance(vehicle_id, bool) else None
    except TypeError:
        index = None
    valid = index is not None and (
        MIN_VEHICLE_ID <= index <= MAX_VEHICLE_ID or (allow_broadcast and index == BROADCAST_NODE_ID))
    if not valid:
        extra = f" or {BROADCAST_NODE_ID} (all)" if allow_broadcast else ""
        raise ValueError(f"vehicle_id = {vehicle_id!r} outside [{MIN_VEHICLE_ID}, {MAX_VEHICLE_ID}]{extra}")
    return index


def check_max_thrust(max_thrust_n: float) -> float:
    if not (math.isfinite(max_thrust_n) and 0.0 < max_thrust_n <= THRUST_FULL_SCALE_N):
        raise ValueError(f"max_thrust_n = {max_thrust_n!r} outside (0, {THRUST_FULL_SCALE_N}] N (protocol full scale)")
    return float(max_thrust_n)


def normalised_quaternion(q: Sequence[float], signal: str) -> Quaternion:
    """Unit quaternion from ``q``; ValueError naming ``signal`` if not finite or not unit."""
    if len(q) != 4:
        raise ValueError(f"{signal} must have 4 components (w, x, y, z), got {len(q)}")
    w, x, y, z = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    norm = math.hypot(w, x, y, z)
    # NaN fails the comparison and an infinite component gives an infinite norm.
    if not abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE:
        if not all(math.isfinite(c) for c in (w, x, y, z)):
            raise ValueError(f"{signal} = {(w, x, y, z)!r} is not finite")
        raise ValueError(f"{signal} norm {norm:.6g} differs from 1 by more than {QUATERNION_NORM_TOLERANCE:g}")
    return (w / norm, x / norm, y / norm, z / norm)


def _vector3(v: Sequence[float], signal: str) -> Vector3:
    if len(v) != 3:
        raise ValueError(f"{signal} must have 3 components, got {len(v)}")
    return (float(v[0]), float(v[1]), float(v[2]))


def _thrust(thrust_n: float, max_thrust_n: float, signal: str) -> float:
    thrust = float(thrust_n)
    if not 0.0 <= thrust <= max_thrust_n:
        if not math.isfinite(thrust):
            raise ValueError(f"{signal} = {thrust!r} is not finite")
        raise ValueError(f"{signal} = {thrust!r} N outside [0, T_m = {max_thrust_n:g} N]")
    return thrust


def _attitude_rate_frames(codec: FrameCodec, kinds: tuple[Kind, Kind], node: int, counter: int,
                          q: Sequence[float], w: Sequence[float], thrust_n: float, max_thrust_n: float,
                          prefix: str) -> list[Frame]:
    quaternion = normalised_quaternion(q, f"{kinds[0].name}.quaternion ({prefix} attitude)")
    rate = _vector3(w, f"{kinds[1].name}.body_rate ({prefix} body rate)")
    thrust = _thrust(thrust_n, max_thrust_n, f"{kinds[1].name}.THRUST ({prefix} thrust)")
    return [codec.encode(kinds[0], node, counter, quaternion),
            codec.encode(kinds[1], node, counter, (rate[0], rate[1], rate[2], thrust))]


def encode_setpoint(codec: FrameCodec, setpoint: Setpoint, tick: int,
                    max_thrust_n: float = DEFAULT_MAX_THRUST_N) -> list[Frame]:
    """The two frames (SP_ATT, SP_RATE) of ``setpoint`` in tick ``tick``."""
    node = check_vehicle_id(setpoint.vehicle_id)
    return _attitude_rate_frames(codec, (Kind.SP_ATT, Kind.SP_RATE), node, tick % COUNTER_MODULO,
                                 setpoint.quaternion_wxyz, setpoint.body_rate_rad_s, setpoint.thrust_n,
                                 max_thrust_n, "setpoint")


def encode_tick(codec: FrameCodec, tick: int) -> Frame:
    return codec.encode(Kind.TICK, BROADCAST_NODE_ID, tick % COUNTER_MODULO, (tick,))


def encode_telemetry(codec: FrameCodec, telemetry: Telemetry, counter: int,
                     max_thrust_n: float = THRUST_FULL_SCALE_N) -> list[Frame]:
    """The three frames (TM_ATT, TM_RATE, TM_STATUS) of one telemetry sample."""
    node = check_vehicle_id(telemetry.vehicle_id)
    frames = _attitude_rate_frames(codec, (Kind.TM_ATT, Kind.TM_RATE), node, counter, telemetry.quaternion_wxyz,
                                   telemetry.body_rate_rad_s, telemetry.thrust_n, max_thrust_n, "telemetry")
    status = StatusFlag(telemetry.status)
    flags = tuple(int(bool(status & flag)) for flag in STATUS_FLAG_SIGNALS.values())
    frames.append(codec.encode(Kind.TM_STATUS, node, counter, flags + (
        int(FlightMode(telemetry.flight_mode)), float(telemetry.b_a_hat), int(telemetry.setpoint_tick))))
    return frames


def encode_heartbeat(codec: FrameCodec, heartbeat: Heartbeat, counter: int) -> Frame:
    return codec.encode(Kind.HEARTBEAT, heartbeat.node_id, counter,
                        (int(Health(heartbeat.health)), int(NodeMode(heartbeat.mode)), int(heartbeat.uptime_s)))


def encode_command(codec: FrameCodec, command: Command, counter: int) -> Frame:
    target = check_vehicle_id(command.target, allow_broadcast=True)
    return codec.encode(Kind.COMMAND, target, counter,
                        (int(bool(command.arm)), int(FlightMode(command.flight_mode))))


def encode_estop(codec: FrameCodec, estop: EStop, counter: int) -> Frame:
    target = check_vehicle_id(estop.target, allow_broadcast=True)
    return codec.encode(Kind.ESTOP, target, counter, (int(estop.code),))


# --------------------------------------------------------------------------- receive side
def received_quaternion(values: Sequence[float], kind: Kind) -> Quaternion:
    """Normalised quaternion of a decoded *_ATT frame; OUT_OF_RANGE if its norm is off."""
    norm = math.sqrt(sum(c * c for c in values))
    if abs(norm - 1.0) > QUATERNION_DECODE_TOLERANCE:
        raise RejectedFrame(Reason.OUT_OF_RANGE, f"{kind.name} quaternion norm {norm:.6f}")
    return tuple(c / norm for c in values)  # type: ignore[return-value]


def received_thrust(thrust_n: float, max_thrust_n: float, kind: Kind) -> float:
    """Thrust of a decoded *_RATE frame; OUT_OF_RANGE above T_m (+ half an LSB)."""
    if thrust_n > max_thrust_n + 0.5 * THRUST_SCALE_N:
        raise RejectedFrame(Reason.OUT_OF_RANGE, f"{kind.name}.THRUST {thrust_n:g} N > T_m {max_thrust_n:g} N")
    return thrust_n


def status_from_values(values: Sequence[float | int]) -> StatusFlag:
    status = StatusFlag(0)
    for bit, flag in zip(values, STATUS_FLAG_SIGNALS.values()):
        if bit:
            status |= flag
    return status

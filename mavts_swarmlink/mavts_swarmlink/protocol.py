"""Swarmlink protocol constants: id plan, frame layouts, scaling and timing.

Everything a receiver or a tool must agree on lives here; the DBC file
(``dbc/swarmlink.dbc``) is generated from these tables by
:mod:`mavts_swarmlink.dbcgen` and a test keeps the two equal.

Id plan (classic CAN 2.0A, 11-bit identifiers, 8 data bytes at most)::

    id = kind << 4 | node        kind: 7 bits (priority, lower wins), node: 4 bits

``node`` is the *target* of a downlink frame (a vehicle id, or
:data:`BROADCAST_NODE_ID` for all vehicles) and the *source* of an uplink
frame (a vehicle id, or :data:`LOAD_NODE_ID` for the load computer's
heartbeat). Vehicle ids are 1..14 (the airframe's vehicle index, as in
``mavts_msgs/VehicleSetpoint``), so the plan has room for 14 vehicles.

Every frame starts with the same two fields: ``CRC`` (bits 0-7, CRC-8/AUTOSAR
over the CAN id and data bytes 1..DLC-1, see :mod:`mavts_swarmlink.crc`) and
``CNT`` (bits 8-11, a 4-bit rolling counter). Signals are little-endian
(Intel byte order, DBC ``@1``); bit ``b`` is bit ``b % 8`` of byte ``b // 8``.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

# --------------------------------------------------------------------------- nodes
LOAD_NODE_ID = 0
"""Node id of the load computer (source of its heartbeat)."""
BROADCAST_NODE_ID = 15
"""Target node id meaning 'all vehicles' (downlink ESTOP, COMMAND, TICK)."""
MIN_VEHICLE_ID = 1
MAX_VEHICLE_ID = 14
"""Vehicle ids are 1..14: room for 14 vehicles in the 4-bit node field."""
VEHICLE_IDS = tuple(range(MIN_VEHICLE_ID, MAX_VEHICLE_ID + 1))

NODE_BITS = 4
CAN_ID_BITS = 11
COUNTER_BITS = 4
COUNTER_MODULO = 1 << COUNTER_BITS
TICK_BITS = 16
TICK_MODULO = 1 << TICK_BITS
CRC_START_BIT = 0
CRC_BITS = 8
COUNTER_START_BIT = 8
FIRST_PAYLOAD_BIT = 12


class Kind(enum.IntEnum):
    """Message kind = the 7 high bits of the CAN id; lower value = higher priority."""

    ESTOP = 0       # downlink, highest priority: stop motors, latched
    COMMAND = 1     # downlink: arm/disarm and flight mode
    TICK = 2        # downlink: opens control tick k, ties its setpoint frames together
    SP_ATT = 3      # downlink: setpoint part 1, commanded attitude quaternion
    SP_RATE = 4     # downlink: setpoint part 2, desired body rate and thrust
    TM_ATT = 5      # uplink: telemetry part 1, attitude quaternion
    TM_RATE = 6     # uplink: telemetry part 2, body rate and thrust
    TM_STATUS = 7   # uplink: telemetry part 3, status flags, b_a*, applied tick
    HEARTBEAT = 8   # every node: health, mode, uptime


DOWNLINK_KINDS = frozenset({Kind.ESTOP, Kind.COMMAND, Kind.TICK, Kind.SP_ATT, Kind.SP_RATE})
UPLINK_KINDS = frozenset({Kind.TM_ATT, Kind.TM_RATE, Kind.TM_STATUS, Kind.HEARTBEAT})
SETPOINT_PARTS = (Kind.SP_ATT, Kind.SP_RATE)
TELEMETRY_PARTS = (Kind.TM_ATT, Kind.TM_RATE, Kind.TM_STATUS)

# Which node values are valid for each kind (anything else is 'unknown id').
VALID_NODES: dict[Kind, tuple[int, ...]] = {
    Kind.ESTOP: VEHICLE_IDS + (BROADCAST_NODE_ID,),
    Kind.COMMAND: VEHICLE_IDS + (BROADCAST_NODE_ID,),
    Kind.TICK: (BROADCAST_NODE_ID,),
    Kind.SP_ATT: VEHICLE_IDS,
    Kind.SP_RATE: VEHICLE_IDS,
    Kind.TM_ATT: VEHICLE_IDS,
    Kind.TM_RATE: VEHICLE_IDS,
    Kind.TM_STATUS: VEHICLE_IDS,
    Kind.HEARTBEAT: (LOAD_NODE_ID,) + VEHICLE_IDS,
}


def can_id(kind: Kind, node: int) -> int:
    """CAN id of a frame of ``kind`` for ``node``; ValueError if not in the plan."""
    kind = Kind(kind)
    if node not in VALID_NODES[kind]:
        raise ValueError(f"node id {node!r} is not valid for {kind.name} (valid: {VALID_NODES[kind]})")
    return (int(kind) << NODE_BITS) | node


def parse_can_id(arbitration_id: int) -> tuple[Kind, int] | None:
    """(kind, node) of an 11-bit id, or None when the id is not in the plan."""
    if not 0 <= arbitration_id < (1 << CAN_ID_BITS):
        return None
    kind_value, node = arbitration_id >> NODE_BITS, arbitration_id & ((1 << NODE_BITS) - 1)
    try:
        kind = Kind(kind_value)
    except ValueError:
        return None
    if node not in VALID_NODES[kind]:
        return None
    return kind, node


# --------------------------------------------------------------------------- enums
class Health(enum.IntEnum):
    """Node health in the heartbeat (as Cyphal's uavcan.node.Health)."""

    NOMINAL = 0
    ADVISORY = 1
    CAUTION = 2
    WARNING = 3


class NodeMode(enum.IntEnum):
    """Operating mode of a node in its heartbeat (a vehicle's state machine)."""

    INITIALIZATION = 0
    DISARMED = 1
    ARMED = 2       # following Swarmlink setpoints
    FAILSAFE = 3    # armed, no valid fresh setpoints: vehicle-side failsafe
    ESTOPPED = 4    # emergency stop latched: motors off until a disarm command


class FlightMode(enum.IntEnum):
    """Mission phase commanded by the load computer (mavts_msgs/FlightMode)."""

    IDLE = 0
    TAKEOFF = 1
    FLIGHT = 2
    HOLD = 3
    LANDING = 4


class StatusFlag(enum.IntFlag):
    """Telemetry status bits; values equal mavts_msgs/VehicleTelemetry STATUS_*."""

    ARMED = 1
    FAILSAFE = 2
    THRUST_SATURATED = 4
    JOINT_LIMIT = 8
    SETPOINT_STALE = 16
    ESTOPPED = 32


# --------------------------------------------------------------------------- layouts
@dataclass(frozen=True)
class SignalSpec:
    """One DBC signal: bit position, width, signedness, scaling, valid range, unit.

    ``physical = raw * scale``; the valid range ``[minimum, maximum]`` is
    what an encoder accepts and what a receiver applies (a raw value outside
    it is rejected as out of range even when the CRC is good).
    """

    name: str
    start: int
    length: int
    signed: bool = False
    scale: float = 1
    minimum: float = 0
    maximum: float = 0
    unit: str = ""
    comment: str = ""

    @property
    def raw_min(self) -> int:
        return -(1 << (self.length - 1)) if self.signed else 0

    @property
    def raw_max(self) -> int:
        return (1 << (self.length - 1)) - 1 if self.signed else (1 << self.length) - 1

    @property
    def quantisation_error(self) -> float:
        """Largest rounding error of an encoded value [signal unit]: half an LSB."""
        return 0.5 * self.scale


QUATERNION_SCALE = 0.00025        # [1] per LSB: 13-bit signed, +-4000 -> +-1
BODY_RATE_SCALE_RAD_S = 0.004     # [rad/s] per LSB: 13-bit signed
BODY_RATE_FULL_SCALE_RAD_S = 16.0
THRUST_SCALE_N = 0.005            # [N] per LSB: 13-bit unsigned
THRUST_FULL_SCALE_N = 40.0
"""Protocol full scale of thrust [N]; the vehicles' T_m = 3 m_i g ~ 33 N fits with margin."""
B_A_HAT_SCALE = 0.001             # [rad/s^2] per LSB: 16-bit signed
B_A_HAT_FULL_SCALE = 32.0

_CRC = SignalSpec("CRC", CRC_START_BIT, CRC_BITS, maximum=255, comment="CRC-8/AUTOSAR over CAN id and bytes 1..DLC-1")
_CNT = SignalSpec("CNT", COUNTER_START_BIT, COUNTER_BITS, maximum=15, comment="rolling counter")


def _quat(start: int, name: str) -> SignalSpec:
    return SignalSpec(name, start, 13, True, QUATERNION_SCALE, -1.0, 1.0, "", "unit quaternion component")


def _rate(start: int, name: str) -> SignalSpec:
    return SignalSpec(name, start, 13, True, BODY_RATE_SCALE_RAD_S, -BODY_RATE_FULL_SCALE_RAD_S,
                      BODY_RATE_FULL_SCALE_RAD_S, "rad/s", "body rate, body frame {O_i}")


_THRUST = SignalSpec("THRUST", 51, 13, False, THRUST_SCALE_N, 0.0, THRUST_FULL_SCALE_N, "N",
                     "thrust magnitude along -R_i e3")
_ATT = (_quat(12, "QW"), _quat(25, "QX"), _quat(38, "QY"), _quat(51, "QZ"))
_RATE = (_rate(12, "WX"), _rate(25, "WY"), _rate(38, "WZ"), _THRUST)


@dataclass(frozen=True)
class FrameSpec:
    """Layout of one frame kind: data length and payload signals after CRC, CNT."""

    kind: Kind
    dlc: int
    signals: tuple[SignalSpec, ...]
    comment: str

    @property
    def all_signals(self) -> tuple[SignalSpec, ...]:
        return (_CRC, _CNT) + self.signals


FRAME_SPECS: dict[Kind, FrameSpec] = {
    Kind.ESTOP: FrameSpec(Kind.ESTOP, 2, (
        SignalSpec("CODE", 12, 4, maximum=15, comment="reason code, informational"),), "emergency stop"),
    Kind.COMMAND: FrameSpec(Kind.COMMAND, 2, (
        SignalSpec("ARM", 12, 1, maximum=1, comment="1 arm, 0 disarm (also clears a latched ESTOP)"),
        SignalSpec("FLIGHT_MODE", 13, 3, maximum=max(FlightMode), comment="FlightMode")), "arm/disarm + mode"),
    Kind.TICK: FrameSpec(Kind.TICK, 4, (
        SignalSpec("TICK", 12, TICK_BITS, maximum=TICK_MODULO - 1, comment="control tick k; CNT = k mod 16"),),
        "opens control tick k"),
    Kind.SP_ATT: FrameSpec(Kind.SP_ATT, 8, _ATT, "commanded attitude Rbar_i, body {O_i} -> world {E}"),
    Kind.SP_RATE: FrameSpec(Kind.SP_RATE, 8, _RATE, "desired body rate and thrust"),
    Kind.TM_ATT: FrameSpec(Kind.TM_ATT, 8, _ATT, "attitude R_i, body {O_i} -> world {E}"),
    Kind.TM_RATE: FrameSpec(Kind.TM_RATE, 8, _RATE, "body rate and thrust"),
    Kind.TM_STATUS: FrameSpec(Kind.TM_STATUS, 7, (
        SignalSpec("ARMED", 12, 1, maximum=1),
        SignalSpec("FAILSAFE", 13, 1, maximum=1),
        SignalSpec("THRUST_SAT", 14, 1, maximum=1),
        SignalSpec("JOINT_LIMIT", 15, 1, maximum=1),
        SignalSpec("SP_STALE", 16, 1, maximum=1),
        SignalSpec("ESTOPPED", 17, 1, maximum=1),
        SignalSpec("FLIGHT_MODE", 20, 3, maximum=max(FlightMode), comment="last commanded FlightMode"),
        SignalSpec("BA_HAT", 24, 16, True, B_A_HAT_SCALE, -B_A_HAT_FULL_SCALE, B_A_HAT_FULL_SCALE, "rad/s^2",
                   "adaptive estimate b_a* of (26)"),
        SignalSpec("SP_TICK", 40, TICK_BITS, maximum=TICK_MODULO - 1, comment="tick of the applied setpoint")),
        "status"),
    Kind.HEARTBEAT: FrameSpec(Kind.HEARTBEAT, 7, (
        SignalSpec("HEALTH", 12, 2, maximum=3, comment="Health"),
        SignalSpec("MODE", 14, 3, maximum=max(NodeMode), comment="NodeMode"),
        SignalSpec("UPTIME", 24, 32, maximum=(1 << 32) - 1, unit="s")), "node heartbeat"),
}

STATUS_FLAG_SIGNALS = {"ARMED": StatusFlag.ARMED, "FAILSAFE": StatusFlag.FAILSAFE,
                       "THRUST_SAT": StatusFlag.THRUST_SATURATED, "JOINT_LIMIT": StatusFlag.JOINT_LIMIT,
                       "SP_STALE": StatusFlag.SETPOINT_STALE, "ESTOPPED": StatusFlag.ESTOPPED}

# --------------------------------------------------------------------------- values
QUATERNION_NORM_TOLERANCE = 1e-3
"""Encoder: |‖q‖ − 1| above this raises ValueError; below it q is normalised."""
QUATERNION_DECODE_TOLERANCE = 2e-3
"""Receiver: a decoded quaternion whose norm is off by more is out of range.
Quantisation alone moves the norm by at most 4 · 1.25e-4 = 5e-4."""
VEHICLE_MASS_KG = 1.121
GRAVITY_M_S2 = 9.81
DEFAULT_MAX_THRUST_N = 3.0 * VEHICLE_MASS_KG * GRAVITY_M_S2
"""T_m = 3 m_i g ~ 32.99 N (paper, Table 2); configurable per endpoint, ≤ full scale."""

# Attitude quantisation: every component rounds by at most half an LSB, so
# ‖δq‖ ≤ 2 · 1.25e-4 and the rotation angle between sent and received
# attitude is at most 2 asin(‖δq‖) (renormalisation does not increase it).
QUATERNION_COMPONENT_ERROR = 0.5 * QUATERNION_SCALE
ATTITUDE_QUANTISATION_BOUND_RAD = 2.0 * math.asin(2.0 * QUATERNION_COMPONENT_ERROR)
PAPER_ATTITUDE_TUBE = 0.1563
"""‖e_R̃0‖ bound of the paper's simulation (Section 5.1.3) for comparison."""

# --------------------------------------------------------------------------- timing
TICK_RATE_HZ = 100.0
"""Default control (feedback) tick rate; setpoints go out once per tick."""
BENCH_TICK_RATE_HZ = 200.0
TELEMETRY_RATE_HZ = 25.0
"""Telemetry rate per vehicle, chosen so six vehicles stay below 30 % bus load."""
HEARTBEAT_PERIOD_S = 0.1
OFFLINE_MISSED_HEARTBEATS = 3
OFFLINE_TIMEOUT_S = OFFLINE_MISSED_HEARTBEATS * HEARTBEAT_PERIOD_S
"""A node is offline when no valid heartbeat arrived for 0.3 s (3 missed)."""
SETPOINT_TIMEOUT_S = 0.05
"""Vehicle failsafe: armed and no valid fresh setpoint for 50 ms (5 ticks at 100 Hz)."""
RECOVERY_TICKS = 10
"""Vehicle leaves failsafe after this many consecutive valid ticks."""
MAX_SETPOINT_AGE_S = 0.02
"""A setpoint part received more than 20 ms after its TICK frame is stale."""
MAX_TELEMETRY_SPAN_S = 0.02
"""Telemetry parts of one sample must all arrive within 20 ms of the first."""
RESYNC_TIMEOUT_S = 0.5
"""A stream silent this long accepts any counter again (sender restarted)."""
BITRATE_BIT_S = 1_000_000
BUS_LOAD_TARGET = 0.30
FAILSAFE_THRUST_FRACTION = 0.9
"""Failsafe thrust = this fraction of the last valid thrust (used while the vehicle has no vertical-velocity estimate)."""
FAILSAFE_HOLD_S = 2.0
"""In failsafe the vehicle first holds its height level for this long, then descends [s]."""
FAILSAFE_DESCENT_RATE_M_S = 0.5
"""Controlled failsafe descent rate [m/s, down]: touchdown as from a 1.3 cm drop."""
FAILSAFE_VELOCITY_GAIN_1_S = 2.0
"""Vertical-velocity feedback of the failsafe (a 0.5 s time constant) [1/s]."""
FAILSAFE_HEIGHT_GAIN_1_S = 0.8
"""Height feedback of the failsafe: each vehicle follows its own height profile (keeps the load's tilt) [1/s]."""
FAILSAFE_ACCEL_LIMIT_M_S2 = 0.3 * GRAVITY_M_S2
"""|vertical acceleration| the failsafe commands: thrust within ±30 % of the hover share [m/s²]."""
HOVER_SHARE_TIME_CONSTANT_S = 1.0
"""Low-pass of the valid thrust setpoints that is the vehicle's hover-share estimate [s]."""
FAILSAFE_LANDED_SPEED_M_S = 0.1
FAILSAFE_LANDED_S = 1.0
"""Descending and slower than FAILSAFE_LANDED_SPEED_M_S for this long: landed, thrust off [s]."""
REENGAGE_RAMP_S = 0.3
"""Leaving FAILSAFE, the thrust goes from the failsafe's to the controller's linearly over this time [s]."""
VERTICAL_VELOCITY_MAX_AGE_S = 0.1
"""An older vertical-velocity estimate is not used: the failsafe falls back to the thrust fraction [s]."""


def serial_delta(new: int, old: int, modulo: int) -> int:
    """Signed distance new − old on a counter ring of size ``modulo``.

    Result in [−modulo/2, modulo/2): positive means ``new`` is ahead of ``old``
    (serial number arithmetic, RFC 1982); wrap-around needs no special case.
    """
    half = modulo >> 1
    return ((new - old + half) % modulo) - half

"""Vehicle-side Swarmlink endpoint: what a vehicle's flight controller does on CAN.

It accepts only valid, fresh setpoints for its own id, applies the
failsafe when none arrive within the timeout, obeys COMMAND and ESTOP, and
sends telemetry and heartbeats. The object is pure: every method takes the
time ``now_s`` (monotonic seconds) from the caller, and the bus is optional
(``handle`` works on frames handed in directly), so a ROS node or the plant
wraps it in a few lines and tests are deterministic.

The failsafe setpoint is level at the last yaw; its thrust comes from
:mod:`mavts_swarmlink.failsafe_descent` (hold height, then a controlled descent
at a stated rate on the vehicle's own vertical-velocity estimate, thrust off once
landed) while the host feeds a fresh vertical velocity (:meth:`VehicleEndpoint.estimate`),
else ``failsafe_thrust_fraction`` × the last valid thrust.

State machine (heartbeat MODE)::

    DISARMED --COMMAND arm--> ARMED (if N consecutive valid ticks, else FAILSAFE)
    ARMED --no valid setpoint for setpoint_timeout_s--> FAILSAFE
    FAILSAFE --recovery_ticks consecutive valid ticks--> ARMED (thrust ramped over reengage_ramp_s)
    any --ESTOP--> ESTOPPED --COMMAND disarm--> DISARMED
    ARMED/FAILSAFE --COMMAND disarm--> DISARMED
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import can

from mavts_swarmlink.codec import FrameCodec, default_codec
from mavts_swarmlink.endpoint_base import EndpointBase, TxFrames, next_due_s
from mavts_swarmlink.failsafe_descent import DescentConfig, DescentPhase, FailsafeDescent, HoverShare
from mavts_swarmlink.frames import (Heartbeat, Setpoint, Telemetry, check_max_thrust, check_vehicle_id,
                                    encode_heartbeat, encode_telemetry, received_quaternion, received_thrust)
from mavts_swarmlink.integrity import StreamSequence
from mavts_swarmlink.protocol import (BROADCAST_NODE_ID, COUNTER_MODULO, DEFAULT_MAX_THRUST_N, FAILSAFE_THRUST_FRACTION,
                                      HEARTBEAT_PERIOD_S, LOAD_NODE_ID, MAX_SETPOINT_AGE_S, OFFLINE_TIMEOUT_S,
                                      RECOVERY_TICKS, REENGAGE_RAMP_S, RESYNC_TIMEOUT_S, SETPOINT_TIMEOUT_S,
                                      TELEMETRY_PARTS, TELEMETRY_RATE_HZ, TICK_MODULO, VERTICAL_VELOCITY_MAX_AGE_S,
                                      FlightMode, Health, Kind, NodeMode, StatusFlag, serial_delta)
from mavts_swarmlink.reasons import Reason, RejectedFrame


@dataclass(frozen=True)
class VehicleConfig:
    """Parameters of one vehicle endpoint (times in seconds of the caller's clock)."""

    vehicle_id: int
    max_thrust_n: float = DEFAULT_MAX_THRUST_N
    """T_m [N]: setpoints above it are rejected (OUT_OF_RANGE)."""
    setpoint_timeout_s: float = SETPOINT_TIMEOUT_S
    """Armed and no valid setpoint for longer than this: FAILSAFE."""
    recovery_ticks: int = RECOVERY_TICKS
    """Consecutive valid ticks needed to leave FAILSAFE (and to arm into ARMED)."""
    max_setpoint_age_s: float = MAX_SETPOINT_AGE_S
    """A setpoint part received later than this after its TICK is STALE."""
    heartbeat_period_s: float = HEARTBEAT_PERIOD_S
    telemetry_period_s: float = 1.0 / TELEMETRY_RATE_HZ
    load_offline_timeout_s: float = OFFLINE_TIMEOUT_S
    """The load computer is offline after this long without its heartbeat."""
    resync_timeout_s: float = RESYNC_TIMEOUT_S
    failsafe_thrust_fraction: float = FAILSAFE_THRUST_FRACTION
    """Failsafe thrust = this fraction of the last valid thrust [1] (no vertical-velocity estimate)."""
    descent: DescentConfig = DescentConfig()
    """The controlled failsafe descent (with a vertical-velocity estimate)."""
    vertical_velocity_max_age_s: float = VERTICAL_VELOCITY_MAX_AGE_S
    reengage_ramp_s: float = REENGAGE_RAMP_S
    """Leaving FAILSAFE: thrust ramps from the failsafe's to the setpoint's over this time [s]."""

    def __post_init__(self) -> None:
        check_vehicle_id(self.vehicle_id)
        check_max_thrust(self.max_thrust_n)
        for name in ("setpoint_timeout_s", "max_setpoint_age_s", "heartbeat_period_s", "telemetry_period_s",
                     "load_offline_timeout_s", "resync_timeout_s",
                     "vertical_velocity_max_age_s", "reengage_ramp_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} = {value!r} must be a positive finite time [s]")
        if not (isinstance(self.recovery_ticks, int) and self.recovery_ticks >= 1):
            raise ValueError(f"recovery_ticks = {self.recovery_ticks!r} must be an integer >= 1")
        if not 0.0 <= self.failsafe_thrust_fraction <= 1.0:
            raise ValueError(f"failsafe_thrust_fraction = {self.failsafe_thrust_fraction!r} outside [0, 1]")


@dataclass(frozen=True)
class VehicleReport:
    """What the vehicle's own estimator and controller know, for its telemetry."""

    quaternion_wxyz: tuple[float, float, float, float]
    """Attitude R_i, body {O_i} -> world {E}."""
    body_rate_rad_s: tuple[float, float, float]
    """ω_i [rad/s; body {O_i}]."""
    thrust_n: float
    b_a_hat: float = 0.0
    """Adaptive estimate b_a* of law (26) [rad/s²]."""
    thrust_saturated: bool = False
    joint_limit: bool = False


@dataclass(frozen=True)
class VehicleOutput:
    """What the flight controller tracks now."""

    mode: NodeMode
    setpoint: Setpoint | None
    """Setpoint to track (the latest valid one, or the failsafe one); None: motors off."""
    tick: int | None
    """Tick of the applied Swarmlink setpoint; None when it is not a received one."""


def vertical_fraction(q: tuple[float, float, float, float]) -> float:
    """e3' R e3 of the attitude ``q``: the share of a thrust along -R e3 that lifts (1 when level)."""
    _, x, y, _ = q
    return 1.0 - 2.0 * (x * x + y * y)


def level_quaternion(q: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """Zero-tilt attitude with the yaw ψ of ``q`` about e3 (z down): (cos ψ/2, 0, 0, sin ψ/2)."""
    w, x, y, z = q
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))


class VehicleEndpoint(EndpointBase):
    """Swarmlink endpoint of vehicle ``config.vehicle_id``.

    Parameters
    ----------
    config
        Validated parameters.
    bus
        Optional python-can bus for :meth:`poll` and the ``send_*`` methods.
    start_time_s
        Clock value at start, for the heartbeat's uptime.

    Notes
    -----
    Not thread-safe: one thread (or one executor callback group) per endpoint.
    """

    def __init__(self, config: VehicleConfig, bus: can.BusABC | None = None, start_time_s: float = 0.0,
                 codec: FrameCodec | None = None) -> None:
        super().__init__(bus, codec or default_codec(), start_time_s)
        self.config = config
        self.vehicle_id = config.vehicle_id
        self.mode = NodeMode.DISARMED
        self.flight_mode = FlightMode.IDLE
        self.last_setpoint: Setpoint | None = None
        self.last_setpoint_tick: int | None = None
        self.last_valid_time_s: float | None = None
        self.valid_streak = 0
        self.load_heartbeat: Heartbeat | None = None
        self.load_heartbeat_time_s: float | None = None
        self.estop_code: int | None = None
        # Current tick: number, receive time, parts received for this vehicle.
        self.tick: int | None = None
        self.tick_time_s = 0.0
        self._parts: list[tuple | None] = [None, None]
        self._tick_delivered = False
        self._tick_stream = StreamSequence(config.resync_timeout_s, TICK_MODULO)
        self._streams: dict[int, StreamSequence] = {}
        self._rejections_since_heartbeat = 0
        self._telemetry_counter = 0
        self._next_telemetry_s = start_time_s
        self._collected: list[Setpoint] | None = None  # filled only inside poll()
        self.ticks_accepted = 0
        self.setpoints_delivered = 0
        self.telemetry_sent = 0
        """Telemetry samples (3 frames each) handed to the bus."""
        self.heartbeats_sent = 0
        self.hover_share = HoverShare(config.descent.hover_time_constant_s)
        """Hover-share estimate [N]: low-pass of the lifting part of the valid thrust setpoints while ARMED."""
        self.descent = FailsafeDescent(config.descent)
        self.vertical_velocity_m_s: float | None = None
        self.vertical_velocity_time_s: float | None = None
        self.height_z_m: float | None = None
        self._ramp: tuple[float, float] | None = None  # (start [s], failsafe thrust [N]) of a re-engagement

    # ----------------------------------------------------------------- receive
    def handle(self, message: can.Message, now_s: float) -> Reason:
        """Classify and, when valid, apply one received frame; returns its outcome."""
        try:
            frame = self.codec.decode(message.arbitration_id, message.data, message.is_extended_id,
                                      message.is_remote_frame, message.is_error_frame)
            reason = self._apply(frame.kind, frame.node, frame.counter, frame.values, now_s)
        except RejectedFrame as rejected:
            reason = rejected.reason
        self.counters[reason.value] += 1
        if reason not in (Reason.DECODED, Reason.IGNORED):
            self._rejections_since_heartbeat += 1
        return reason

    def _stream(self, arbitration_id: int) -> StreamSequence:
        stream = self._streams.get(arbitration_id)
        if stream is None:
            stream = self._streams[arbitration_id] = StreamSequence(self.config.resync_timeout_s)
        return stream

    def _apply(self, kind: Kind, node: int, counter: int, values: tuple, now_s: float) -> Reason:
        if kind in (Kind.SP_ATT, Kind.SP_RATE):
            # Value checks first (out_of_range precedes ignored, as for every receiver).
            if kind == Kind.SP_ATT:
                part: tuple = received_quaternion(values, kind)
            else:
                part = (values[0], values[1], values[2], received_thrust(values[3], self.config.max_thrust_n, kind))
            if node != self.vehicle_id:
                return Reason.IGNORED
            return self._setpoint_part(kind, counter, part, now_s)
        if kind == Kind.TICK:
            return self._tick(values[0], now_s)
        if kind in (Kind.ESTOP, Kind.COMMAND):
            if node not in (self.vehicle_id, BROADCAST_NODE_ID):
                return Reason.IGNORED
            reason = self._stream((int(kind) << 4) | node).check(counter, now_s)
            if reason is Reason.DECODED and kind == Kind.ESTOP:
                self._estop(values[0])
            elif reason is Reason.DECODED:
                self._command(bool(values[0]), values[1], now_s)
            return reason
        if kind == Kind.HEARTBEAT and node == LOAD_NODE_ID:
            reason = self._stream((int(kind) << 4) | node).check(counter, now_s)
            if reason is Reason.DECODED:
                self.load_heartbeat = Heartbeat(node, Health(values[0]), NodeMode(values[1]), values[2])
                self.load_heartbeat_time_s = now_s
            return reason
        return Reason.IGNORED  # other vehicles' uplink

    def _tick(self, tick: int, now_s: float) -> Reason:
        reason = self._tick_stream.check(tick, now_s)
        if reason is not Reason.DECODED:
            return reason
        if not self._tick_delivered and any(part is not None for part in self._parts):
            self.counters[Reason.INCOMPLETE.value] += 1
        self.tick, self.tick_time_s = tick, now_s
        self.ticks_accepted += 1
        self._parts = [None, None]
        self._tick_delivered = False
        return Reason.DECODED

    def _setpoint_part(self, kind: Kind, counter: int, part: tuple, now_s: float) -> Reason:
        if self.tick is None:
            return Reason.OUT_OF_ORDER  # before any TICK: its tick frame is missing
        delta = serial_delta(counter, self.tick % COUNTER_MODULO, COUNTER_MODULO)
        if delta > 0:
            return Reason.OUT_OF_ORDER  # ahead of the TICK it belongs to
        if delta < 0:
            return Reason.STALE  # a part of an older tick
        index = 0 if kind == Kind.SP_ATT else 1
        if self._tick_delivered or self._parts[index] is not None:
            return Reason.DUPLICATE
        if now_s - self.tick_time_s > self.config.max_setpoint_age_s:
            return Reason.STALE
        self._parts[index] = part
        if self._parts[0] is not None and self._parts[1] is not None:
            self._deliver(now_s)
        return Reason.DECODED

    def _deliver(self, now_s: float) -> None:
        quaternion, rate = self._parts
        assert quaternion is not None and rate is not None
        setpoint = Setpoint(self.vehicle_id, quaternion, (rate[0], rate[1], rate[2]), rate[3])
        self._tick_delivered = True
        self.setpoints_delivered += 1
        consecutive = (self.last_setpoint_tick is not None and self.last_valid_time_s is not None
                       and serial_delta(self.tick, self.last_setpoint_tick, TICK_MODULO) == 1
                       and now_s - self.last_valid_time_s <= self.config.setpoint_timeout_s)
        self.valid_streak = self.valid_streak + 1 if consecutive else 1
        self.last_setpoint, self.last_setpoint_tick, self.last_valid_time_s = setpoint, self.tick, now_s
        if self.mode == NodeMode.ARMED:
            self.hover_share.update(setpoint.thrust_n * vertical_fraction(setpoint.quaternion_wxyz), now_s)
        if self._collected is not None:
            self._collected.append(setpoint)
        if self.mode == NodeMode.FAILSAFE and self.valid_streak >= self.config.recovery_ticks:
            self._ramp = (now_s, self.failsafe_setpoint(now_s).thrust_n)
            self.mode = NodeMode.ARMED

    def _estop(self, code: int) -> None:
        self.mode = NodeMode.ESTOPPED
        self.estop_code = code

    def _command(self, arm: bool, flight_mode: int, now_s: float) -> None:
        self.flight_mode = FlightMode(flight_mode)
        if not arm:
            self.mode = NodeMode.DISARMED
        elif self.mode == NodeMode.DISARMED:
            self.mode = NodeMode.ARMED if self._streak_ok(now_s) else NodeMode.FAILSAFE
            if self.mode == NodeMode.FAILSAFE:
                self.descent.start(now_s)

    def _fresh(self, now_s: float) -> bool:
        return self.last_valid_time_s is not None and now_s - self.last_valid_time_s <= self.config.setpoint_timeout_s

    def _streak_ok(self, now_s: float) -> bool:
        return self._fresh(now_s) and self.valid_streak >= self.config.recovery_ticks

    # ----------------------------------------------------------------- state
    def update(self, now_s: float) -> NodeMode:
        """Apply timeouts at time ``now_s``: ARMED without a fresh setpoint becomes FAILSAFE."""
        if self.mode == NodeMode.ARMED and not self._fresh(now_s):
            self.mode = NodeMode.FAILSAFE
            self.valid_streak = 0
            self.descent.start(now_s)
        elif self.mode == NodeMode.FAILSAFE and not self._fresh(now_s):
            self.valid_streak = 0
        return self.mode

    def output(self, now_s: float) -> VehicleOutput:
        """The setpoint the flight controller must track at ``now_s`` (after :meth:`update`)."""
        mode = self.update(now_s)
        if mode == NodeMode.ARMED:
            return VehicleOutput(mode, self._ramped(self.last_setpoint, now_s), self.last_setpoint_tick)
        if mode == NodeMode.FAILSAFE:
            return VehicleOutput(mode, self.failsafe_setpoint(now_s), None)
        return VehicleOutput(mode, None, None)

    def _ramped(self, setpoint: Setpoint | None, now_s: float) -> Setpoint | None:
        """The setpoint with its thrust blended from the failsafe's while the re-engagement ramp runs."""
        if self._ramp is None or setpoint is None:
            return setpoint
        start_s, from_n = self._ramp
        share = (now_s - start_s) / self.config.reengage_ramp_s
        if share >= 1.0:
            self._ramp = None
            return setpoint
        thrust = from_n + max(0.0, share) * (setpoint.thrust_n - from_n)
        return Setpoint(setpoint.vehicle_id, setpoint.quaternion_wxyz, setpoint.body_rate_rad_s, thrust)

    def estimate(self, vertical_velocity_m_s: float, now_s: float, height_z_m: float | None = None) -> None:
        """The flight controller's vertical velocity [m/s; {E}, z down] and height z [m; {E}, z down] at
        ``now_s`` (its EKF's; height optional)."""
        if math.isfinite(vertical_velocity_m_s):
            self.vertical_velocity_m_s, self.vertical_velocity_time_s = float(vertical_velocity_m_s), now_s
            self.height_z_m = float(height_z_m) if height_z_m is not None and math.isfinite(height_z_m) else None

    def _velocity(self, now_s: float) -> float | None:
        if self.vertical_velocity_time_s is None or \
                now_s - self.vertical_velocity_time_s > self.config.vertical_velocity_max_age_s:
            return None
        return self.vertical_velocity_m_s

    def failsafe_phase(self, now_s: float) -> DescentPhase | None:
        """Phase of the controlled descent as of the last :meth:`output` or :meth:`failsafe_setpoint` (the descent
        advances when its thrust is computed, so call this after them); None when not in failsafe or without it
        (thrust fraction)."""
        if self.update(now_s) != NodeMode.FAILSAFE or self.hover_share.thrust_n is None or \
                self._velocity(now_s) is None:
            return None
        return self.descent.phase

    def failsafe_setpoint(self, now_s: float | None = None) -> Setpoint:
        """Level attitude at the last yaw, zero body rate; thrust of the controlled descent at ``now_s``
        (with a hover share and a fresh vertical velocity), else a fraction of the last thrust."""
        last = self.last_setpoint
        if last is None:
            return Setpoint(self.vehicle_id, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
        velocity = None if now_s is None else self._velocity(now_s)
        hover = self.hover_share.thrust_n
        if velocity is None or hover is None:
            thrust = self.config.failsafe_thrust_fraction * last.thrust_n
        else:
            thrust = self.descent.thrust_n(hover, velocity, now_s, self.config.max_thrust_n, self.height_z_m)
        return Setpoint(self.vehicle_id, level_quaternion(last.quaternion_wxyz), (0.0, 0.0, 0.0), thrust)

    def load_online(self, now_s: float) -> bool:
        return (self.load_heartbeat_time_s is not None
                and now_s - self.load_heartbeat_time_s <= self.config.load_offline_timeout_s)

    def status(self, now_s: float, report: VehicleReport | None = None) -> StatusFlag:
        mode = self.update(now_s)
        flags = StatusFlag(0)
        if mode in (NodeMode.ARMED, NodeMode.FAILSAFE):
            flags |= StatusFlag.ARMED
        if mode == NodeMode.FAILSAFE:
            flags |= StatusFlag.FAILSAFE
        if mode == NodeMode.ESTOPPED:
            flags |= StatusFlag.ESTOPPED
        if self.last_valid_time_s is None or now_s - self.last_valid_time_s > self.config.max_setpoint_age_s:
            flags |= StatusFlag.SETPOINT_STALE
        if report is not None and report.thrust_saturated:
            flags |= StatusFlag.THRUST_SATURATED
        if report is not None and report.joint_limit:
            flags |= StatusFlag.JOINT_LIMIT
        return flags

    def health(self, now_s: float) -> Health:
        mode = self.update(now_s)
        if mode == NodeMode.ESTOPPED:
            return Health.WARNING
        if mode == NodeMode.FAILSAFE:
            return Health.CAUTION
        if self._rejections_since_heartbeat or (mode == NodeMode.ARMED and not self.load_online(now_s)):
            return Health.ADVISORY
        return Health.NOMINAL

    # ----------------------------------------------------------------- transmit
    def heartbeat_frames(self, now_s: float) -> TxFrames:
        heartbeat = Heartbeat(self.vehicle_id, self.health(now_s), self.mode, self.uptime_s(now_s))
        self._rejections_since_heartbeat = 0
        return [encode_heartbeat(self.codec, heartbeat, self.next_counter(Kind.HEARTBEAT, self.vehicle_id))]

    def telemetry_frames(self, report: VehicleReport, now_s: float) -> TxFrames:
        """The three frames of one telemetry sample; ValueError on a bad report, nothing consumed."""
        telemetry = Telemetry(self.vehicle_id, report.quaternion_wxyz, report.body_rate_rad_s, report.thrust_n,
                              self.status(now_s, report), self.flight_mode, report.b_a_hat,
                              self.last_setpoint_tick or 0)
        frames = encode_telemetry(self.codec, telemetry, self._telemetry_counter)
        self._telemetry_counter = (self._telemetry_counter + 1) % COUNTER_MODULO
        return frames

    def send_telemetry(self, report: VehicleReport, now_s: float) -> int:
        sent = self.transmit(self.telemetry_frames(report, now_s), now_s)
        self.telemetry_sent += sent == len(TELEMETRY_PARTS)
        return sent

    def send_heartbeat(self, now_s: float) -> int:
        sent = super().send_heartbeat(now_s)
        self.heartbeats_sent += sent
        return sent

    def send_due(self, now_s: float, report: VehicleReport | None = None) -> int:
        """Send the heartbeat and (given a report) the telemetry when their periods are due."""
        sent = self.send_heartbeat_if_due(now_s, self.config.heartbeat_period_s)
        if report is not None and now_s >= self._next_telemetry_s:
            self._next_telemetry_s = next_due_s(self._next_telemetry_s, self.config.telemetry_period_s, now_s)
            sent += self.send_telemetry(report, now_s)
        return sent

    def poll(self, now_s: float, max_frames: int = 10_000, rx_timestamps: bool = False) -> list[Setpoint]:
        """Handle every frame waiting on the bus; returns the setpoints delivered."""
        return self.poll_collected(now_s, max_frames, rx_timestamps)

    def counters_snapshot(self) -> Counter[str]:
        return Counter(self.counters)

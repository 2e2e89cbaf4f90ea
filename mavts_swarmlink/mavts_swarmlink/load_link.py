"""Load-side Swarmlink endpoint: the load computer's end of the one-to-many bus.

Sends one tick of setpoints (TICK + two frames per vehicle), commands,
emergency stops and its own heartbeat; receives telemetry and heartbeats
and keeps, per vehicle, the last-seen time, counters by outcome and the
online state (offline after 3 missed heartbeats). Pure like the vehicle
endpoint: every method takes ``now_s`` and the bus is optional.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Iterable

import can

from mavts_swarmlink.codec import FrameCodec, default_codec
from mavts_swarmlink.endpoint_base import EndpointBase, TxFrames
from mavts_swarmlink.frames import (Command, EStop, Heartbeat, Setpoint, Telemetry, check_max_thrust, check_vehicle_id,
                                    encode_command, encode_estop, encode_heartbeat, encode_setpoint, encode_tick,
                                    received_quaternion, received_thrust, status_from_values)
from mavts_swarmlink.integrity import GroupAssembler, StreamSequence
from mavts_swarmlink.protocol import (BROADCAST_NODE_ID, DEFAULT_MAX_THRUST_N, HEARTBEAT_PERIOD_S, LOAD_NODE_ID,
                                      MAX_TELEMETRY_SPAN_S, OFFLINE_TIMEOUT_S, RESYNC_TIMEOUT_S, TELEMETRY_PARTS,
                                      TICK_MODULO, UPLINK_KINDS, FlightMode, Health, Kind, NodeMode, parse_can_id)
from mavts_swarmlink.reasons import Reason, RejectedFrame, new_counters

DEFAULT_VEHICLE_IDS = (1, 2, 3, 4, 5, 6)
ESTOP_REPEATS = 3
"""An emergency stop goes out this many times (new counter each) against frame loss."""


@dataclass(frozen=True)
class LinkConfig:
    """Parameters of the load-side link (times in seconds of the caller's clock)."""

    vehicle_ids: tuple[int, ...] = DEFAULT_VEHICLE_IDS
    max_thrust_n: float = DEFAULT_MAX_THRUST_N
    """T_m [N]: setpoints above it raise ValueError and are not sent."""
    heartbeat_period_s: float = HEARTBEAT_PERIOD_S
    offline_timeout_s: float = OFFLINE_TIMEOUT_S
    """A vehicle without a valid heartbeat for this long is offline (3 periods)."""
    max_telemetry_span_s: float = MAX_TELEMETRY_SPAN_S
    resync_timeout_s: float = RESYNC_TIMEOUT_S
    estop_repeats: int = ESTOP_REPEATS

    def __post_init__(self) -> None:
        if not self.vehicle_ids or len(set(self.vehicle_ids)) != len(self.vehicle_ids):
            raise ValueError(f"vehicle_ids = {self.vehicle_ids!r} must be non-empty and distinct")
        for vehicle_id in self.vehicle_ids:
            check_vehicle_id(vehicle_id)
        check_max_thrust(self.max_thrust_n)
        for name in ("heartbeat_period_s", "offline_timeout_s", "max_telemetry_span_s", "resync_timeout_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} = {value!r} must be a positive finite time [s]")
        if self.offline_timeout_s < self.heartbeat_period_s:
            raise ValueError(f"offline_timeout_s = {self.offline_timeout_s} is shorter than one heartbeat period")
        if not (isinstance(self.estop_repeats, int) and self.estop_repeats >= 1):
            raise ValueError(f"estop_repeats = {self.estop_repeats!r} must be an integer >= 1")


@dataclass
class VehicleLinkHealth:
    """Link state of one vehicle as the load computer sees it."""

    vehicle_id: int
    online: bool = False
    last_seen_s: float | None = None
    """Receive time of the last valid frame of any kind from this vehicle."""
    last_heartbeat_s: float | None = None
    heartbeat: Heartbeat | None = None
    telemetry: Telemetry | None = None
    telemetry_time_s: float | None = None
    counters: Counter[str] = field(default_factory=new_counters)
    """Frames from this vehicle by outcome (Reason.value)."""
    telemetry_count: int = 0
    """Telemetry samples delivered (whole)."""
    heartbeat_count: int = 0


class LoadLink(EndpointBase):
    """Load-side endpoint.

    Parameters
    ----------
    config
        Validated parameters (which vehicles, T_m, timing).
    bus
        Optional python-can bus for :meth:`poll` and the ``send_*`` methods.
    start_tick
        First tick number (16 bits, wraps).
    start_time_s
        Clock value at start, for the heartbeat's uptime.

    Notes
    -----
    Not thread-safe: one thread (or one executor callback group) per link.
    """

    def __init__(self, config: LinkConfig = LinkConfig(), bus: can.BusABC | None = None, start_tick: int = 0,
                 start_time_s: float = 0.0, codec: FrameCodec | None = None) -> None:
        super().__init__(bus, codec or default_codec(), start_time_s)
        self.config = config
        self.next_tick = start_tick % TICK_MODULO
        self.node_mode = NodeMode.DISARMED
        """Mode this node reports in its heartbeat; the host sets it."""
        self.node_health = Health.NOMINAL
        self.vehicles = {v: VehicleLinkHealth(v) for v in config.vehicle_ids}
        self._streams: dict[int, StreamSequence] = {}
        self._assemblers = {v: GroupAssembler(len(TELEMETRY_PARTS), config.max_telemetry_span_s)
                            for v in config.vehicle_ids}
        self._collected: list[Telemetry | Heartbeat] | None = None

    # ----------------------------------------------------------------- transmit
    def tick_frames(self, setpoints: Iterable[Setpoint]) -> TxFrames:
        """Frames of the next tick: TICK, then SP_ATT, SP_RATE of each vehicle.

        Every setpoint is checked first: one bad value raises ValueError
        (naming vehicle and signal) and no frame of the tick is returned.
        Does not advance the tick (``send_tick`` does).
        """
        tick = self.next_tick
        frames = [encode_tick(self.codec, tick)]
        seen: set[int] = set()
        for setpoint in setpoints:
            if setpoint.vehicle_id in seen:
                raise ValueError(f"vehicle_id = {setpoint.vehicle_id} appears twice in one tick")
            seen.add(setpoint.vehicle_id)
            try:
                frames += encode_setpoint(self.codec, setpoint, tick, self.config.max_thrust_n)
            except ValueError as error:
                raise ValueError(f"vehicle {setpoint.vehicle_id!r}: {error}") from None
        return frames

    def send_tick(self, setpoints: Iterable[Setpoint], now_s: float) -> int:
        """Send one tick of setpoints; returns its tick number. ValueError: nothing sent."""
        frames = self.tick_frames(setpoints)
        tick = self.next_tick
        self.next_tick = (tick + 1) % TICK_MODULO
        self.transmit(frames, now_s)
        return tick

    def command_frames(self, arm: bool, flight_mode: FlightMode, target: int = BROADCAST_NODE_ID) -> TxFrames:
        command = Command(target, bool(arm), FlightMode(flight_mode))
        frame = encode_command(self.codec, command, self._peek_counter(Kind.COMMAND, target))
        self.next_counter(Kind.COMMAND, target)
        return [frame]

    def send_command(self, arm: bool, flight_mode: FlightMode, now_s: float, target: int = BROADCAST_NODE_ID) -> int:
        return self.transmit(self.command_frames(arm, flight_mode, target), now_s)

    def estop_frames(self, target: int = BROADCAST_NODE_ID, code: int = 0) -> TxFrames:
        frames = []
        for _ in range(self.config.estop_repeats):
            frames.append(encode_estop(self.codec, EStop(target, code), self._peek_counter(Kind.ESTOP, target)))
            self.next_counter(Kind.ESTOP, target)
        return frames

    def send_estop(self, now_s: float, target: int = BROADCAST_NODE_ID, code: int = 0) -> int:
        return self.transmit(self.estop_frames(target, code), now_s)

    def heartbeat_frames(self, now_s: float) -> TxFrames:
        heartbeat = Heartbeat(LOAD_NODE_ID, self.node_health, self.node_mode, self.uptime_s(now_s))
        return [encode_heartbeat(self.codec, heartbeat, self.next_counter(Kind.HEARTBEAT, LOAD_NODE_ID))]

    def send_due(self, now_s: float) -> int:
        """Send the heartbeat when its period is due."""
        return self.send_heartbeat_if_due(now_s, self.config.heartbeat_period_s)

    def _peek_counter(self, kind: Kind, node: int) -> int:
        # Encoding validates first; the counter advances only for a frame that exists.
        return self._tx_counters.get((kind, node), 0)

    # ----------------------------------------------------------------- receive
    def handle(self, message: can.Message, now_s: float) -> Reason:
        """Classify and, when valid, apply one received frame; returns its outcome."""
        parsed = None if message.is_extended_id else parse_can_id(message.arbitration_id)
        vehicle = self.vehicles.get(parsed[1]) if parsed is not None and parsed[0] in UPLINK_KINDS else None
        try:
            frame = self.codec.decode(message.arbitration_id, message.data, message.is_extended_id,
                                      message.is_remote_frame, message.is_error_frame)
            part = self._checked_part(frame.kind, frame.values)
            if frame.kind not in UPLINK_KINDS or vehicle is None:
                reason = Reason.IGNORED  # downlink, or a vehicle this link does not serve
            else:
                reason = self._apply(vehicle, frame.kind, frame.counter, part, message.arbitration_id, now_s)
        except RejectedFrame as rejected:
            reason = rejected.reason
        self.counters[reason.value] += 1
        if vehicle is not None:
            vehicle.counters[reason.value] += 1
            if reason is Reason.DECODED:
                vehicle.last_seen_s = now_s
        return reason

    def _checked_part(self, kind: Kind, values: tuple) -> tuple:
        """Values with the semantic checks the DBC cannot express (OUT_OF_RANGE raised)."""
        if kind == Kind.TM_ATT:
            return received_quaternion(values, kind)
        if kind == Kind.TM_RATE:
            return (values[0], values[1], values[2], received_thrust(values[3], self.config.max_thrust_n, kind))
        return values

    def _apply(self, vehicle: VehicleLinkHealth, kind: Kind, counter: int, part: tuple, arbitration_id: int,
               now_s: float) -> Reason:
        stream = self._streams.get(arbitration_id)
        if stream is None:
            stream = self._streams[arbitration_id] = StreamSequence(self.config.resync_timeout_s)
        values = part
        if kind == Kind.HEARTBEAT:
            heartbeat = Heartbeat(vehicle.vehicle_id, Health(values[0]), NodeMode(values[1]), values[2])
            reason = stream.check(counter, now_s)
            if reason is Reason.DECODED:
                vehicle.heartbeat, vehicle.last_heartbeat_s, vehicle.online = heartbeat, now_s, True
                vehicle.heartbeat_count += 1
                if self._collected is not None:
                    self._collected.append(heartbeat)
            return reason
        reason = stream.classify(counter, now_s)
        if reason is not Reason.DECODED:
            return reason
        assembler = self._assemblers[vehicle.vehicle_id]
        before = assembler.incomplete
        reason, parts = assembler.add(TELEMETRY_PARTS.index(kind), counter, part, now_s)
        vehicle.counters[Reason.INCOMPLETE.value] += assembler.incomplete - before
        self.counters[Reason.INCOMPLETE.value] += assembler.incomplete - before
        if reason is Reason.DECODED:
            stream.accept(counter, now_s)
        if parts is not None:
            (quaternion, rate, status) = parts
            telemetry = Telemetry(vehicle.vehicle_id, quaternion, rate[:3], rate[3], status_from_values(status[:6]),
                                  FlightMode(status[6]), status[7], status[8])
            vehicle.telemetry, vehicle.telemetry_time_s = telemetry, now_s
            vehicle.telemetry_count += 1
            if self._collected is not None:
                self._collected.append(telemetry)
        return reason

    def update(self, now_s: float) -> list[tuple[int, bool]]:
        """Apply the offline timeout at ``now_s``; returns (vehicle_id, online) of each change."""
        changes = []
        for vehicle in self.vehicles.values():
            online = (vehicle.last_heartbeat_s is not None
                      and now_s - vehicle.last_heartbeat_s <= self.config.offline_timeout_s)
            if online != vehicle.online:
                vehicle.online = online
                changes.append((vehicle.vehicle_id, online))
        return changes

    def poll(self, now_s: float, max_frames: int = 10_000,
             rx_timestamps: bool = False) -> list[Telemetry | Heartbeat]:
        """Handle every frame waiting on the bus, then the offline timeouts.

        Returns the telemetry samples and heartbeats delivered, in order.
        """
        return self.poll_collected(now_s, max_frames, rx_timestamps)

    def online(self, now_s: float) -> dict[int, bool]:
        self.update(now_s)
        return {v: h.online for v, h in self.vehicles.items()}

"""A passive bus monitor: every receiver's checks, applied to all the traffic.

The monitor routes each frame to the receiver that would judge it on the
real bus: downlink frames to the addressed vehicle endpoint (broadcasts to
all; the outcome reported is vehicle 1's, as all see the same), uplink
frames and vehicle heartbeats to a load link that serves every vehicle id.
So a capture decoded offline is judged exactly as the endpoints judge it
live, with the frames' timestamps as the clock.
"""
from __future__ import annotations

from collections import Counter

import can

from mavts_swarmlink.codec import FrameCodec, default_codec
from mavts_swarmlink.load_link import LinkConfig, LoadLink
from mavts_swarmlink.protocol import (BROADCAST_NODE_ID, DOWNLINK_KINDS, LOAD_NODE_ID, THRUST_FULL_SCALE_N, VEHICLE_IDS,
                                      Kind, parse_can_id)
from mavts_swarmlink.reasons import Reason, RejectedFrame, new_counters
from mavts_swarmlink.vehicle_endpoint import VehicleConfig, VehicleEndpoint


class BusMonitor:
    """Classify every frame of a capture; counts by outcome in ``counters``.

    Thrust is checked against the protocol full scale (a capture does not
    say each vehicle's T_m).
    """

    def __init__(self, codec: FrameCodec | None = None, max_thrust_n: float = THRUST_FULL_SCALE_N) -> None:
        self.codec = codec or default_codec()
        self.link = LoadLink(LinkConfig(vehicle_ids=VEHICLE_IDS, max_thrust_n=max_thrust_n), codec=self.codec)
        self.vehicles = {v: VehicleEndpoint(VehicleConfig(v, max_thrust_n=max_thrust_n), codec=self.codec)
                         for v in VEHICLE_IDS}
        self.counters: Counter[str] = new_counters()

    def handle(self, message: can.Message, now_s: float) -> Reason:
        parsed = None if message.is_extended_id else parse_can_id(message.arbitration_id)
        if parsed is None:
            try:
                self.codec.decode(message.arbitration_id, message.data, message.is_extended_id,
                                  message.is_remote_frame, message.is_error_frame)
                reason = Reason.DECODED  # pragma: no cover - an id outside the plan never decodes
            except RejectedFrame as rejected:
                reason = rejected.reason
        else:
            kind, node = parsed
            if kind in DOWNLINK_KINDS and node != BROADCAST_NODE_ID:
                reason = self.vehicles[node].handle(message, now_s)
            elif kind in DOWNLINK_KINDS or (kind == Kind.HEARTBEAT and node == LOAD_NODE_ID):
                reasons = [vehicle.handle(message, now_s) for vehicle in self.vehicles.values()]
                reason = reasons[0]
            else:
                reason = self.link.handle(message, now_s)
        self.counters[reason.value] += 1
        return reason

    def incomplete_groups(self) -> int:
        """Setpoint and telemetry groups abandoned with a part missing."""
        return self.link.counters[Reason.INCOMPLETE.value] + sum(
            v.counters[Reason.INCOMPLETE.value] for v in self.vehicles.values())

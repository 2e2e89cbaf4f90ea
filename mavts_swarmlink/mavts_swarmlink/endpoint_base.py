"""What both endpoints share: the optional bus, tx counters, heartbeat timing."""
from __future__ import annotations

import time
from collections import Counter

import can

from mavts_swarmlink.bus import BUS_ERRORS
from mavts_swarmlink.codec import FrameCodec
from mavts_swarmlink.frames import Frame
from mavts_swarmlink.protocol import COUNTER_MODULO, Kind
from mavts_swarmlink.reasons import new_counters

TxFrames = list[Frame]
MAX_RX_TIMESTAMP_AGE_S = 1.0
"""A receive timestamp older than this (or in the future) is not trusted."""


def next_due_s(due_s: float, period_s: float, now_s: float) -> float:
    """The next due time of a periodic frame sent at ``now_s`` (was due at ``due_s``).

    Keeps the grid (no drift) while on time; after a stall of more than a
    period it restarts the grid from ``now_s`` instead of sending a burst.
    """
    following = due_s + period_s
    return following if following > now_s else now_s + period_s


def receive_time_s(message: can.Message, now_s: float) -> float:
    """The frame's receive time on the monotonic clock, from python-can's timestamp.

    python-can stamps a received frame with wall-clock seconds (SocketCAN:
    the kernel's receive time; virtual: the send time). Judging a frame's
    age by that stamp, not by when the host got round to handling it, keeps
    a busy host from calling fresh frames stale. Falls back to ``now_s``
    (which must be ``time.monotonic()``-based) when the stamp is missing or
    implausible.
    """
    stamp = message.timestamp
    if not stamp:
        return now_s
    received = stamp - (time.time() - time.monotonic())
    if abs(now_s - received) > MAX_RX_TIMESTAMP_AGE_S:
        return now_s
    return min(received, now_s)  # a frame that arrived during this poll counts at now_s


def to_message(frame: Frame, timestamp_s: float = 0.0) -> can.Message:
    """A python-can message (classic, 11-bit id) for one encoded frame."""
    arbitration_id, data = frame
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False, timestamp=timestamp_s)


class EndpointBase:
    """Bus access and counters of an endpoint; subclasses define ``handle``."""

    def __init__(self, bus: can.BusABC | None, codec: FrameCodec, start_time_s: float) -> None:
        self.bus = bus
        self.codec = codec
        self.start_time_s = start_time_s
        self.counters: Counter[str] = new_counters()
        """Received frames by outcome (Reason.value), plus 'incomplete' groups."""
        self.tx_frames = 0
        self.tx_errors = 0
        """Frames python-can refused to send (a full socketcan queue, a bus that is down)."""
        self.rx_errors = 0
        """Receives that raised (a bus that went away); the poll stops there and the frames wait."""
        self._tx_counters: dict[tuple[Kind, int], int] = {}
        self._next_heartbeat_s = start_time_s

    def handle(self, message: can.Message, now_s: float):  # pragma: no cover - abstract
        raise NotImplementedError

    def uptime_s(self, now_s: float) -> int:
        return max(0, int(now_s - self.start_time_s))

    def next_counter(self, kind: Kind, node: int) -> int:
        """Rolling counter for the next frame of stream (kind, node)."""
        counter = self._tx_counters.get((kind, node), 0)
        self._tx_counters[(kind, node)] = (counter + 1) % COUNTER_MODULO
        return counter

    def transmit(self, frames: TxFrames, now_s: float) -> int:
        """Send already-encoded frames; returns how many python-can accepted."""
        if self.bus is None:
            raise RuntimeError("this endpoint has no bus: use the *_frames methods and send them yourself")
        sent = 0
        for frame in frames:
            try:
                self.bus.send(to_message(frame, now_s))
            except BUS_ERRORS:
                self.tx_errors += 1  # the frame is lost; the next tick or period sends a fresh one
            else:
                sent += 1
        self.tx_frames += sent
        return sent

    def receive_all(self, now_s: float, max_frames: int, rx_timestamps: bool = False) -> int:
        """Hand every waiting frame (at most ``max_frames``) to ``handle``.

        With ``rx_timestamps`` each frame is judged at its receive time
        (:func:`receive_time_s`; needs ``now_s`` from ``time.monotonic()``),
        otherwise at ``now_s``.
        """
        if self.bus is None:
            raise RuntimeError("this endpoint has no bus: call handle() with each received frame")
        handled = 0
        while handled < max_frames:
            try:
                message = self.bus.recv(timeout=0.0)
            except BUS_ERRORS:
                self.rx_errors += 1
                break
            if message is None:
                break
            self.handle(message, receive_time_s(message, now_s) if rx_timestamps else now_s)
            handled += 1
        return handled

    def update(self, now_s: float):  # pragma: no cover - abstract
        """Apply the endpoint's timeouts at ``now_s``."""
        raise NotImplementedError

    def poll_collected(self, now_s: float, max_frames: int, rx_timestamps: bool) -> list:
        """Handle every waiting frame, then the timeouts; returns what ``handle`` delivered.

        Subclasses' ``handle`` appends delivered items to ``self._collected``
        while it is a list (setpoints on a vehicle, telemetry/heartbeats on the load).
        """
        self._collected = collected = []
        try:
            self.receive_all(now_s, max_frames, rx_timestamps)
        finally:
            self._collected = None
        self.update(now_s)
        return collected

    def heartbeat_frames(self, now_s: float) -> TxFrames:  # pragma: no cover - abstract
        raise NotImplementedError

    def send_heartbeat(self, now_s: float) -> int:
        return self.transmit(self.heartbeat_frames(now_s), now_s)

    def send_heartbeat_if_due(self, now_s: float, period_s: float) -> int:
        if now_s < self._next_heartbeat_s:
            return 0
        self._next_heartbeat_s = next_due_s(self._next_heartbeat_s, period_s, now_s)
        return self.send_heartbeat(now_s)

"""The vehicles' status as it is on the CAN bus, heard by the harness itself.

``vehicles/telemetry`` is published by the Swarmlink node: a row that kills that node cannot see the vehicles
through it until the restarted node is up. :class:`BusWatch` is the harness's own listener on the flight's
bus (a client of the ``mavts_tcp`` hub, or SocketCAN ``vcan0``): it decodes every vehicle's TM_STATUS frame
and keeps (timestamp [s, epoch], vehicle id, status) per frame, the frame's timestamp being when the vehicle
sent it (``mavts_tcp``: the sender's clock; SocketCAN: the kernel's receive stamp). A frame the codec
rejects is counted, never judged.
"""
from __future__ import annotations

import threading

from mavts_bringup.hil_graph import parse_can
from mavts_swarmlink.bus import BUS_ERRORS, BusConfig, open_device
from mavts_swarmlink.codec import default_codec
from mavts_swarmlink.frames import status_from_values
from mavts_swarmlink.protocol import Kind, StatusFlag, parse_can_id
from mavts_swarmlink.reasons import RejectedFrame

RECV_TIMEOUT_S = 0.05


class BusWatch:
    """Listen on the bus ``can`` (a ``--can`` value) in a thread until :meth:`stop`; ``statuses`` as above."""

    def __init__(self, can: str) -> None:
        choice = parse_can(can)
        self._bus = open_device(BusConfig(interface=choice.interface, channel=choice.channel))
        self._codec = default_codec()
        self.statuses: list[tuple[float, int, StatusFlag]] = []
        self.rejected = 0
        self.bus_errors: list[str] = []
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._listen, name="bus-watch", daemon=True)
        self._thread.start()

    def _listen(self) -> None:
        while not self._stopping.is_set():
            try:
                message = self._bus.recv(RECV_TIMEOUT_S)
            except BUS_ERRORS as error:
                self.bus_errors.append(f"{type(error).__name__}: {error}")
                return
            parsed = None if message is None or message.is_extended_id else parse_can_id(message.arbitration_id)
            if parsed is None or parsed[0] != Kind.TM_STATUS:
                continue
            try:
                decoded = self._codec.decode(message.arbitration_id, message.data)
            except RejectedFrame:
                self.rejected += 1
                continue
            self.statuses.append((message.timestamp, decoded.node, status_from_values(decoded.values[:6])))

    def stop(self) -> None:
        self._stopping.set()
        self._thread.join(timeout=5.0)
        self._bus.shutdown()

    def all_failsafe_after(self, after_s: float) -> float | None:
        """First time at or after ``after_s`` [s, epoch] when every vehicle heard before it reports FAILSAFE."""
        return self._all_after(after_s, lambda status: bool(status & StatusFlag.FAILSAFE))

    def all_out_of_failsafe_after(self, after_s: float) -> float | None:
        """First time at or after ``after_s`` [s, epoch] when every vehicle heard before it reports no FAILSAFE."""
        return self._all_after(after_s, lambda status: not status & StatusFlag.FAILSAFE)

    def _all_after(self, after_s: float, holds) -> float | None:
        vehicles = {vehicle for t, vehicle, _ in self.statuses if t < after_s}
        latest: dict[int, StatusFlag] = {}
        for t, vehicle, status in sorted((row for row in self.statuses if row[0] >= after_s), key=lambda r: r[0]):
            latest[vehicle] = status  # only reports sent after after_s count
            if vehicles and all(v in latest and holds(latest[v]) for v in vehicles):
                return t
        return None

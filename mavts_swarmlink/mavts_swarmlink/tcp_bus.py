"""``mavts_tcp``: the python-can interface of a CAN bus over TCP on the loopback, between processes.

``can.Bus(interface="mavts_tcp", channel="127.0.0.1:29536")`` connects to the hub
(:mod:`mavts_swarmlink.tcp_hub`) at that address; every frame one bus sends, every other bus on the hub
receives, in order, whatever process it lives in. python-can's ``virtual`` bus does this inside one process
only; SocketCAN's ``vcan`` needs a kernel module. The channel is ``HOST:PORT`` or ``PORT`` and the host must
be a loopback address (ValueError naming ``channel`` otherwise). mavts_swarmlink registers the class under
python-can's entry point group ``can.interface`` (setup.cfg).

A hub that goes away looks like a bus that went away: a receive or send on the broken connection raises
``can.CanOperationError`` (opening without a hub, ``can.CanInitializationError``), so
:class:`~mavts_swarmlink.bus.ReopeningBus` closes the bus and reopens it, reconnecting, once the hub is back.
Received frames carry the sender's timestamp (``time.time()`` when it sent them), as python-can's virtual
bus does.
"""
from __future__ import annotations

import select
import socket
import threading
import time
from collections import deque
from typing import Any

import can

from mavts_swarmlink.tcp_wire import INTERFACE_NAME, WireError, decode, encode, parse_address, split_records

CONNECT_TIMEOUT_S = 1.0
SEND_TIMEOUT_S = 0.5
"""A send the hub's socket does not take within this [s] breaks the connection (the hub never stops reading)."""
READ_BYTES = 65536


class TcpCanBus(can.BusABC):
    """A python-can bus on a ``mavts_tcp`` hub (see the module docstring).

    Parameters
    ----------
    channel
        The hub's address, ``HOST:PORT`` or ``PORT`` (host 127.0.0.1); loopback only.
    receive_own_messages
        Also receive the frames this bus sends (as python-can's other interfaces offer).
    connect_timeout_s, send_timeout_s
        Limits [s] of connecting and of one send.
    fd
        CAN FD frames may be sent (the protocol this bus reports).
    """

    def __init__(self, channel: Any, can_filters: can.typechecking.CanFilters | None = None,
                 receive_own_messages: bool = False, connect_timeout_s: float = CONNECT_TIMEOUT_S,
                 send_timeout_s: float = SEND_TIMEOUT_S, fd: bool = False, **kwargs: object) -> None:
        host, port = parse_address(str(channel), "channel")
        for name, value in (("connect_timeout_s", connect_timeout_s), ("send_timeout_s", send_timeout_s)):
            if not 0.0 < float(value) <= 60.0:
                raise ValueError(f"{name} = {value!r} must be in (0, 60] s")
        self.channel = str(channel)
        self.channel_info = f"{INTERFACE_NAME} hub {host}:{port}"
        self.receive_own_messages = receive_own_messages
        self._can_protocol = can.CanProtocol.CAN_FD if fd else can.CanProtocol.CAN_20
        try:
            self._sock = socket.create_connection((host, port), timeout=float(connect_timeout_s))
        except OSError as error:
            raise can.CanInitializationError(
                f"{INTERFACE_NAME}: no CAN hub at {host}:{port} ({error}); start one with "
                f"python -m mavts_swarmlink.tcp_hub --port {port}") from error
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # frames are small and urgent
        self._sock.settimeout(float(send_timeout_s))
        self._inbox = bytearray()
        self._ready: deque[can.Message] = deque()
        self._send_lock = threading.Lock()
        self._broken = ""
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    def _break(self, why: str) -> can.CanOperationError:
        """Mark the connection dead (every later call raises too); the error to raise."""
        if not self._broken:
            self._broken = why
            try:
                self._sock.close()
            except OSError:
                pass
        return can.CanOperationError(f"{self.channel_info}: {self._broken}")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._ready:
            return self._ready.popleft(), False
        if self._broken:
            raise self._break(self._broken)
        deadline = None if timeout is None else time.monotonic() + max(0.0, timeout)
        while True:
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                readable, _, _ = select.select([self._sock], [], [], wait)
            except (OSError, ValueError) as error:
                raise self._break(f"connection lost ({error})") from None
            if readable:
                try:
                    data = self._sock.recv(READ_BYTES)
                except OSError as error:
                    raise self._break(f"connection lost ({error})") from None
                if not data:
                    raise self._break("the hub closed the connection (the bus went away)")
                self._inbox.extend(data)
                try:
                    records = split_records(self._inbox)
                except WireError as error:
                    raise self._break(f"bad record from the hub: {error}") from None
                self._ready.extend(decode(record, self.channel) for record in records)
                if self._ready:
                    return self._ready.popleft(), False
            if deadline is not None and time.monotonic() >= deadline:
                return None, False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Put ``msg`` on the bus; ``timeout`` is not used (the send limit is ``send_timeout_s``).

        Raises ValueError (a frame the format cannot carry, or CAN FD on a bus opened without ``fd``) and
        ``can.CanOperationError`` (the connection is gone).
        """
        if msg.is_fd and self._can_protocol is not can.CanProtocol.CAN_FD:
            raise ValueError(f"{self.channel_info}: message.is_fd: open the bus with fd=True to send CAN FD")
        record = encode(msg, time.time())
        with self._send_lock:
            if self._broken:
                raise self._break(self._broken)
            try:
                self._sock.sendall(record)
            except OSError as error:  # timeout included: part of the record may be out, the stream is lost
                raise self._break(f"send failed ({error})") from None
        if self.receive_own_messages:
            own = decode(record, self.channel)
            own.is_rx = False
            self._ready.append(own)

    def shutdown(self) -> None:
        if not self._broken:
            self._broken = "shut down"
            try:
                self._sock.close()
            except OSError:
                pass
        super().shutdown()

    @staticmethod
    def _detect_available_configs() -> list[can.typechecking.AutoDetectedConfig]:
        return []  # a hub does not announce itself; its address is configuration

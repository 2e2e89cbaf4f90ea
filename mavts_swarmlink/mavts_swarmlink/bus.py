"""Open a python-can bus for Swarmlink from configuration, optionally logging every frame.

``interface="virtual"`` (default) is python-can's in-process bus: buses
with the same channel in one process see each other, nothing leaves the
process. ``socketcan`` opens ``vcan0`` (see ``scripts/vcan_up.sh``) or a real
``can0``; any other python-can interface and channel is passed through.
``udp_multicast`` is refused: it sends multicast off the loopback.

Logging uses python-can's own writers, chosen by the file suffix
(``.asc`` Vector ASC, ``.blf`` Vector BLF, ``.log`` candump -L, ``.csv``),
so captures open in standard tools and in ``scripts/mavts swarmlink decode``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import can

from mavts_swarmlink.protocol import BITRATE_BIT_S

DEFAULT_INTERFACE = "virtual"
DEFAULT_CHANNEL = "swarmlink"
FORBIDDEN_INTERFACES = frozenset({"udp_multicast"})
SYSFS_NET = Path("/sys/class/net")


@dataclass(frozen=True)
class BusConfig:
    """Which bus to open.

    ``bitrate`` is passed to interfaces that set it themselves; a SocketCAN
    device gets its bitrate from ``ip link`` (``scripts/vcan_up.sh``).
    """

    interface: str = DEFAULT_INTERFACE
    channel: str = DEFAULT_CHANNEL
    bitrate: int = BITRATE_BIT_S
    """[bit/s]"""
    receive_own_messages: bool = False
    log_path: str | None = None
    """Log every sent and received frame here (suffix picks the python-can writer)."""
    options: Mapping[str, Any] = field(default_factory=dict)
    """Extra keyword arguments for ``can.Bus``."""

    def __post_init__(self) -> None:
        if not self.interface or not isinstance(self.interface, str):
            raise ValueError(f"interface = {self.interface!r} must be a python-can interface name")
        if self.interface in FORBIDDEN_INTERFACES:
            raise ValueError(f"interface = {self.interface!r} is not allowed: it sends multicast off the loopback")
        if self.interface not in can.interfaces.VALID_INTERFACES:
            raise ValueError(f"interface = {self.interface!r} is not a python-can interface "
                             f"(valid: {sorted(can.interfaces.VALID_INTERFACES)})")
        if not self.channel:
            raise ValueError("channel must not be empty")
        if not (isinstance(self.bitrate, int) and self.bitrate > 0):
            raise ValueError(f"bitrate = {self.bitrate!r} must be a positive integer [bit/s]")


def socketcan_available(channel: str = "vcan0") -> bool:
    """True when the network device ``channel`` exists (SocketCAN, Linux)."""
    return (SYSFS_NET / channel).exists()


class LoggedBus:
    """A bus proxy that writes every sent and received frame with a python-can writer.

    Every logged frame carries ``channel`` (the configured channel name):
    frames we send have none of their own, and python-can's candump writer
    would label them with its default, ``vcan0``, whatever the bus.
    """

    def __init__(self, bus: can.BusABC, log_path: str | Path, channel: str) -> None:
        self.bus = bus
        self.channel = channel
        self.writer = can.Logger(str(log_path))
        self.channel_info = getattr(bus, "channel_info", "")

    def send(self, message: can.Message, timeout: float | None = None) -> None:
        self.bus.send(message, timeout)
        self.writer.on_message_received(self._for_log(message, is_rx=False, timestamp=time.time()))

    def recv(self, timeout: float | None = None) -> can.Message | None:
        message = self.bus.recv(timeout)
        if message is not None:
            logged = message if message.channel is not None else \
                self._for_log(message, is_rx=True, timestamp=message.timestamp)
            self.writer.on_message_received(logged)
        return message

    def _for_log(self, message: can.Message, is_rx: bool, timestamp: float) -> can.Message:
        return can.Message(timestamp=timestamp, arbitration_id=message.arbitration_id,
                           is_extended_id=message.is_extended_id, is_remote_frame=message.is_remote_frame,
                           is_error_frame=message.is_error_frame, is_fd=message.is_fd, dlc=message.dlc,
                           data=message.data, is_rx=is_rx,
                           channel=message.channel if message.channel is not None else self.channel)

    def shutdown(self) -> None:
        try:
            self.writer.stop()
        finally:
            self.bus.shutdown()

    def __enter__(self) -> "LoggedBus":
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()


def open_bus(config: BusConfig = BusConfig()) -> can.BusABC | LoggedBus:
    """Open the bus ``config`` names; wrap it in a :class:`LoggedBus` when ``log_path`` is set.

    Raises
    ------
    OSError
        A SocketCAN device that does not exist (with the command to create it).
    """
    kwargs: dict[str, Any] = dict(config.options)
    if config.interface == "socketcan":
        if not socketcan_available(config.channel):
            raise OSError(f"SocketCAN device {config.channel!r} does not exist on this machine "
                          f"(for vcan0: sudo scripts/vcan_up.sh; it needs the vcan kernel module)")
    elif config.interface != "virtual":
        kwargs.setdefault("bitrate", config.bitrate)
    bus = can.Bus(interface=config.interface, channel=config.channel,
                  receive_own_messages=config.receive_own_messages, **kwargs)
    if config.log_path:
        return LoggedBus(bus, config.log_path, config.channel)
    return bus

"""Open a python-can bus for Swarmlink from configuration, optionally logging every frame.

``interface="virtual"`` (default) is python-can's in-process bus: buses
with the same channel in one process see each other, nothing leaves the
process. ``socketcan`` opens ``vcan0`` (see ``scripts/vcan_up.sh``) or a real
``can0``; any other python-can interface and channel is passed through.
``udp_multicast`` is refused: it sends multicast off the loopback.

Logging uses python-can's own writers, chosen by the file suffix
(``.asc`` Vector ASC, ``.blf`` Vector BLF, ``.log`` candump -L, ``.csv``),
so captures open in standard tools and in ``scripts/mavts swarmlink decode``.

:class:`ReopeningBus` keeps a node on the bus when the device goes away: a
receive that raises means the bus is gone, so it is closed and reopened
with a bounded back-off; sends while it is down raise ``CanOperationError``,
which the endpoints count as transmit errors.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import can

from mavts_swarmlink.protocol import BITRATE_BIT_S

DEFAULT_INTERFACE = "virtual"
DEFAULT_CHANNEL = "swarmlink"
FORBIDDEN_INTERFACES = frozenset({"udp_multicast"})
SYSFS_NET = Path("/sys/class/net")
BUS_ERRORS = (can.CanError, OSError)
"""What python-can raises when a bus cannot send, receive or open (SocketCAN: CanOperationError with errno)."""
FIRST_REOPEN_BACKOFF_S = 0.1
MAX_REOPEN_BACKOFF_S = 1.0
"""A bus that went away is retried after 0.1 s, then twice as long each failed attempt, at most 1 s apart."""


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


APPENDABLE_LOG_SUFFIXES = frozenset({".log", ".csv", ".blf"})
"""python-can writers that can append; an ``.asc`` log is rewritten when it is opened again."""


class LoggedBus:
    """A bus proxy that writes every sent and received frame with a python-can writer.

    A log that exists is appended to (candump ``.log``, ``.csv``, ``.blf``), so a node restarted during a run
    adds to the run's capture instead of erasing what it logged before. Every logged frame carries ``channel`` (the configured channel name):
    frames we send have none of their own, and python-can's candump writer
    would label them with its default, ``vcan0``, whatever the bus.
    """

    def __init__(self, bus: can.BusABC, log_path: str | Path, channel: str) -> None:
        self.bus = bus
        self.channel = channel
        appendable = Path(log_path).suffix.lower() in APPENDABLE_LOG_SUFFIXES
        self.writer = can.Logger(str(log_path), **({"append": True} if appendable else {}))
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


def open_device(config: BusConfig = BusConfig()) -> can.BusABC:
    """Open the bus ``config`` names, without logging.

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
    return can.Bus(interface=config.interface, channel=config.channel,
                   receive_own_messages=config.receive_own_messages, **kwargs)


def open_bus(config: BusConfig = BusConfig()) -> can.BusABC | LoggedBus:
    """Open the bus ``config`` names (:func:`open_device`); wrap it in a :class:`LoggedBus` when ``log_path`` is set."""
    bus = open_device(config)
    if config.log_path:
        return LoggedBus(bus, config.log_path, config.channel)
    return bus


BusStateCallback = Callable[[bool, str], None]
"""Called with (up, why) each time a :class:`ReopeningBus` goes down or comes back."""


class ReopeningBus:
    """A bus that reopens itself after it failed, with a bounded back-off.

    Parameters
    ----------
    opener
        Opens the underlying bus; called once here (its errors propagate: a
        bus that cannot open at start is a configuration error) and again
        after each failure.
    clock
        Monotonic seconds for the back-off (the caller's clock).
    on_change
        Told when the bus goes down and when it is back.

    Notes
    -----
    A receive that raises (``can.CanError``, ``OSError``) means the bus is
    gone: the bus is shut down and reopened at the next ``send``/``recv``
    after the back-off (0.1 s, doubling up to 1 s; back to 0.1 s once it
    opens). A send that raises is left to the caller (a full transmit queue
    clears by itself; the endpoints count it). While the bus is down
    ``recv`` returns None and ``send`` raises ``can.CanOperationError``.
    """

    def __init__(self, opener: Callable[[], can.BusABC], clock: Callable[[], float] = time.monotonic,
                 on_change: BusStateCallback | None = None, first_backoff_s: float = FIRST_REOPEN_BACKOFF_S,
                 max_backoff_s: float = MAX_REOPEN_BACKOFF_S) -> None:
        if not 0.0 < first_backoff_s <= max_backoff_s:
            raise ValueError(f"first_backoff_s = {first_backoff_s!r} must be in (0, max_backoff_s = {max_backoff_s!r}]")
        self._opener = opener
        self._clock = clock
        self._on_change = on_change
        self.first_backoff_s = first_backoff_s
        self.max_backoff_s = max_backoff_s
        self.bus: can.BusABC | None = opener()
        self.channel_info = getattr(self.bus, "channel_info", "")
        self.failures = 0
        """Times the bus failed (a receive raised) or a reopen attempt failed."""
        self.reopens = 0
        """Times the bus was opened again after a failure."""
        self.last_error = ""
        self.down_since_s: float | None = None
        self._backoff_s = first_backoff_s
        self._retry_s = 0.0

    @property
    def up(self) -> bool:
        return self.bus is not None

    def _fail(self, error: BaseException, now_s: float) -> None:
        self.failures += 1
        self.last_error = f"{type(error).__name__}: {error}"
        bus, self.bus = self.bus, None
        if bus is not None:
            self.down_since_s = now_s
            self._backoff_s = self.first_backoff_s
            try:
                bus.shutdown()
            except BUS_ERRORS:
                pass  # it is gone already; nothing to release
            if self._on_change is not None:
                self._on_change(False, self.last_error)
        else:
            self._backoff_s = min(2.0 * self._backoff_s, self.max_backoff_s)
        self._retry_s = now_s + self._backoff_s

    def _reopen_if_due(self) -> bool:
        if self.bus is not None:
            return True
        now_s = self._clock()
        if now_s < self._retry_s - 1e-9:  # a retry due at exactly this poll is not put off by rounding
            return False
        try:
            self.bus = self._opener()
        except BUS_ERRORS as error:
            self._fail(error, now_s)
            return False
        self.reopens += 1
        self._backoff_s = self.first_backoff_s
        if self._on_change is not None:
            self._on_change(True, f"reopened after {now_s - self.down_since_s:.3f} s")
        return True

    def send(self, message: can.Message, timeout: float | None = None) -> None:
        if not self._reopen_if_due():
            raise can.CanOperationError(f"bus is down ({self.last_error}); next reopen in "
                                        f"{max(0.0, self._retry_s - self._clock()):.3f} s")
        self.bus.send(message, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if not self._reopen_if_due():
            return None
        try:
            return self.bus.recv(timeout)
        except BUS_ERRORS as error:
            self._fail(error, self._clock())
            return None

    def shutdown(self) -> None:
        bus, self.bus = self.bus, None
        if bus is not None:
            bus.shutdown()


def open_reopening_bus(config: BusConfig, clock: Callable[[], float] = time.monotonic,
                       on_change: BusStateCallback | None = None) -> tuple[ReopeningBus | LoggedBus, ReopeningBus]:
    """The bus of a node: :class:`ReopeningBus` over ``config``'s device, logged when ``log_path`` is set.

    Returns the bus to use and the :class:`ReopeningBus` (for its state); one
    log file spans every reopen.
    """
    reopening = ReopeningBus(lambda: open_device(config), clock, on_change)
    if config.log_path:
        return LoggedBus(reopening, config.log_path, config.channel), reopening
    return reopening, reopening

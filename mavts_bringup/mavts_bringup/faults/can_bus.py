"""The CAN injector of the fault harness: a python-can bus wrapper between an endpoint and a real bus.

:class:`FaultyBus` is a ``can.BusABC`` around a bus the endpoint would use anyway (python-can's ``virtual``
bus in the offline rows). On the receive side it drops, duplicates, reorders and bit-flips the frames the
endpoint reads and adds bursts of garbage frames; on the send side it refuses frames (``CanOperationError``
as SocketCAN raises it: ``ENETDOWN``, or ``ENOBUFS`` once a transmit queue that stopped draining is full); and
it can be gone (send, receive and open raise ``ENODEV``). Each fault is active in ``[start_s, end_s)`` of the
caller's clock. An :class:`Injector` holds one endpoint's faults, its seeded RNG and the log of what was done,
shared by every bus opened for that endpoint (a bus reopened after it was gone keeps the plan). The code
under test sees only a python-can bus.
"""
from __future__ import annotations

import enum
import errno
import math
import random
from collections import Counter, deque
from dataclasses import dataclass
from typing import Callable

import can


class FaultKind(str, enum.Enum):
    DROP = "drop"                # a received frame is lost (probability per frame)
    DUPLICATE = "duplicate"      # a received frame arrives twice
    REORDER = "reorder"          # frames read in one poll arrive shuffled, up to `window` at a time
    BITFLIP = "bitflip"          # 1 to 3 data bits of a received frame flip
    GARBAGE = "garbage"          # random frames (id, length, bytes) at `rate_hz`
    SEND_ERROR = "send_error"    # every send raises CanOperationError (ENETDOWN)
    BUFFER_FULL = "buffer_full"  # the transmit queue stops draining; beyond `capacity` frames, ENOBUFS
    GONE = "gone"                # the bus is gone: send, receive and open raise (ENODEV)


RX_KINDS = frozenset({FaultKind.DROP, FaultKind.DUPLICATE, FaultKind.REORDER, FaultKind.BITFLIP})
LINUX_CAN_TXQUEUELEN = 10
"""Default transmit queue of a Linux CAN device [frames] (``ip link ... txqueuelen``)."""


@dataclass(frozen=True)
class CanFault:
    """One injection, active while ``start_s <= now < end_s`` [s of the caller's clock]."""

    kind: FaultKind
    start_s: float
    end_s: float
    probability: float = 1.0
    """Per frame (drop, duplicate, bit flip) or per poll (reorder) [1]."""
    window: int = 8
    """Reorder: at most this many frames are shuffled together."""
    rate_hz: float = 5000.0
    """Garbage frames per second."""
    capacity: int = LINUX_CAN_TXQUEUELEN
    """Buffer full: frames the stalled transmit queue still takes."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start_s) and math.isfinite(self.end_s) and self.start_s < self.end_s):
            raise ValueError(f"start_s = {self.start_s!r}, end_s = {self.end_s!r}: need finite start_s < end_s [s]")
        if not 0.0 <= self.probability <= 1.0:
            raise ValueError(f"probability = {self.probability!r} outside [0, 1]")
        if self.window < 2:
            raise ValueError(f"window = {self.window!r} must be >= 2 frames")
        if not self.rate_hz > 0.0:
            raise ValueError(f"rate_hz = {self.rate_hz!r} must be > 0 [1/s]")
        if self.capacity < 0:
            raise ValueError(f"capacity = {self.capacity!r} must be >= 0 frames")

    def active(self, now_s: float) -> bool:
        return self.start_s <= now_s < self.end_s


@dataclass(frozen=True)
class Injection:
    """One thing the injector did: when, what, and to which frame (None: no frame, e.g. an open).

    ``overtaken_id``: for ``overtook``, the frame this one now arrives before although it was sent after it.
    """

    time_s: float
    action: str
    arbitration_id: int | None
    overtaken_id: int | None = None


class Injector:
    """The faults of one endpoint's bus, its RNG and the log of what was injected."""

    def __init__(self, name: str, faults: tuple[CanFault, ...], clock: Callable[[], float], seed: int) -> None:
        self.name = name
        self.faults = faults
        self.clock = clock
        self.rng = random.Random(seed)
        self.log: list[Injection] = []
        self.delivered = 0
        """Frames handed to the endpoint (legitimate, duplicated or garbage)."""

    def record(self, action: str, arbitration_id: int | None = None, overtaken_id: int | None = None) -> None:
        self.log.append(Injection(self.clock(), action, arbitration_id, overtaken_id))

    def counts(self) -> Counter[str]:
        return Counter(entry.action for entry in self.log)

    def active(self, kind: FaultKind, now_s: float) -> CanFault | None:
        return next((f for f in self.faults if f.kind is kind and f.active(now_s)), None)

    def raise_if_gone(self, operation: str) -> None:
        if self.active(FaultKind.GONE, self.clock()) is not None:
            self.record(f"gone_{operation}")
            raise can.CanOperationError(f"Failed to {operation}: No such device", errno.ENODEV)

    def refuse_open_if_gone(self, channel: str) -> None:
        """OSError (ENODEV) while the bus is gone, as opening a missing SocketCAN device raises."""
        if self.active(FaultKind.GONE, self.clock()) is not None:
            self.record("gone_open")
            raise OSError(errno.ENODEV, f"CAN device {channel!r} does not exist")

    def open(self, channel: str) -> "FaultyBus":
        """A new bus for this endpoint on the virtual ``channel`` (see :meth:`refuse_open_if_gone`)."""
        self.refuse_open_if_gone(channel)
        return FaultyBus(can.Bus(interface="virtual", channel=channel), self)


def _flip_bits(rng: random.Random, data: bytes) -> bytes:
    word = int.from_bytes(data, "little")
    for bit in rng.sample(range(8 * len(data)), rng.randint(1, min(3, 8 * len(data)))):
        word ^= 1 << bit
    return word.to_bytes(len(data), "little")


def _copy(message: can.Message, data: bytes | None = None) -> can.Message:
    # python-can's virtual bus hands one message object to every receiver: never change it in place.
    return can.Message(timestamp=message.timestamp, arbitration_id=message.arbitration_id,
                       is_extended_id=message.is_extended_id, is_remote_frame=message.is_remote_frame,
                       is_error_frame=message.is_error_frame, dlc=None if data is not None else message.dlc,
                       data=message.data if data is None else data, channel=message.channel, is_rx=True)


class FaultyBus(can.BusABC):
    """``inner`` with the faults of ``injector`` applied to what this endpoint sends and receives."""

    def __init__(self, inner: can.BusABC, injector: Injector) -> None:
        super().__init__(channel=getattr(inner, "channel_info", "faulty"))
        self.inner = inner
        self.injector = injector
        self.channel_info = f"faulty({getattr(inner, 'channel_info', '')})"
        self._pending: deque[can.Message] = deque()
        self._shuffled: list[can.Message] = []
        self._tx_queue: deque[can.Message] = deque()
        self._garbage_sent: dict[CanFault, int] = {}

    # ----------------------------------------------------------------- send
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        injector = self.injector
        injector.raise_if_gone("transmit")
        now_s = injector.clock()
        if injector.active(FaultKind.SEND_ERROR, now_s) is not None:
            injector.record("send_refused", msg.arbitration_id)
            raise can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN)
        stalled = injector.active(FaultKind.BUFFER_FULL, now_s)
        if stalled is not None:
            if len(self._tx_queue) >= stalled.capacity:
                injector.record("buffer_full", msg.arbitration_id)
                raise can.CanOperationError("Failed to transmit: No buffer space available", errno.ENOBUFS)
            injector.record("queued", msg.arbitration_id)
            self._tx_queue.append(msg)
            return
        self._drain(timeout)
        self.inner.send(msg, timeout)

    def _drain(self, timeout: float | None = None) -> None:
        # The queue of a stalled controller goes out in order, first, once the bus takes frames again.
        while self._tx_queue:
            self.inner.send(self._tx_queue.popleft(), timeout)

    # ----------------------------------------------------------------- receive
    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        injector = self.injector
        injector.raise_if_gone("receive")
        now_s = injector.clock()
        if injector.active(FaultKind.BUFFER_FULL, now_s) is None:
            self._drain()
        self._add_garbage(now_s)
        while not self._pending:
            message = self.inner.recv(timeout=0.0)
            if message is None:
                self._release_shuffled()
                break
            self._take(message, now_s)
        if not self._pending:
            return None, False
        injector.delivered += 1
        return self._pending.popleft(), False

    def _take(self, message: can.Message, now_s: float) -> None:
        injector, rng = self.injector, self.injector.rng
        drop = injector.active(FaultKind.DROP, now_s)
        if drop is not None and rng.random() < drop.probability:
            injector.record("dropped", message.arbitration_id)
            return
        flip = injector.active(FaultKind.BITFLIP, now_s)
        if flip is not None and message.data and rng.random() < flip.probability:
            injector.record("flipped", message.arbitration_id)
            message = _copy(message, _flip_bits(rng, bytes(message.data)))
        reorder = injector.active(FaultKind.REORDER, now_s)
        if reorder is not None and (self._shuffled or rng.random() < reorder.probability):
            self._shuffled.append(message)
            if len(self._shuffled) >= reorder.window:
                self._release_shuffled()
        else:
            self._pending.append(message)
        duplicate = injector.active(FaultKind.DUPLICATE, now_s)
        if duplicate is not None and rng.random() < duplicate.probability:
            injector.record("duplicated", message.arbitration_id)
            self._pending.append(_copy(message))

    def _release_shuffled(self) -> None:
        if not self._shuffled:
            return
        order = list(range(len(self._shuffled)))
        self.injector.rng.shuffle(order)
        for position, index in enumerate(order):
            frame_id = self._shuffled[index].arbitration_id
            if position != index:
                self.injector.record("reordered", frame_id)
            for later in order[position + 1:]:
                if later < index:
                    self.injector.record("overtook", frame_id, self._shuffled[later].arbitration_id)
            self._pending.append(self._shuffled[index])
        self._shuffled = []

    def _add_garbage(self, now_s: float) -> None:
        # Garbage frame k of a burst is due at start_s + k / rate_hz; each poll delivers every frame due by
        # then, so a burst that ends between two polls is still delivered whole.
        rng = self.injector.rng
        for burst in (f for f in self.injector.faults if f.kind is FaultKind.GARBAGE and f.start_s <= now_s):
            total = math.ceil(round((burst.end_s - burst.start_s) * burst.rate_hz, 6))
            due = min(total, math.floor(round((now_s - burst.start_s) * burst.rate_hz, 6)) + 1)
            for _ in range(due - self._garbage_sent.get(burst, 0)):
                frame_id = rng.randrange(0x800)
                self.injector.record("garbage", frame_id)
                self._pending.append(can.Message(arbitration_id=frame_id, is_extended_id=False, is_rx=True,
                                                 data=bytes(rng.randrange(256) for _ in range(rng.randint(0, 8)))))
            self._garbage_sent[burst] = max(due, self._garbage_sent.get(burst, 0))

    def shutdown(self) -> None:
        try:
            self.inner.shutdown()
        finally:
            super().shutdown()

"""Receiver-side sequence checks shared by the endpoints.

Each CAN id is a *stream* with its own 4-bit rolling counter. A
:class:`StreamSequence` says whether a frame's counter is new (accept),
the same as the last accepted one (duplicate) or behind it (out of order),
using serial number arithmetic so the wrap 15 -> 0 needs no special case.
A stream that has been silent longer than its resync timeout accepts any
counter again: a sender that restarted would otherwise be locked out for
up to 8 frames (or, for the 16-bit tick, 32768 ticks).

:class:`GroupAssembler` puts together the parts of one multi-frame sample
(the three telemetry frames, tied by their common counter) and delivers the
sample only when every part arrived within the stated span: whole or not at
all.
"""
from __future__ import annotations

from typing import Generic, Sequence, TypeVar

from mavts_swarmlink.protocol import COUNTER_MODULO, serial_delta
from mavts_swarmlink.reasons import Reason

T = TypeVar("T")


class StreamSequence:
    """Rolling-counter check of one stream (one CAN id).

    Parameters
    ----------
    resync_timeout_s
        After this long without an accepted frame any counter is accepted.
    modulo
        Size of the counter ring (16 for CNT, 65536 for TICK).
    """

    __slots__ = ("resync_timeout_s", "modulo", "last_counter", "last_time_s")

    def __init__(self, resync_timeout_s: float, modulo: int = COUNTER_MODULO) -> None:
        self.resync_timeout_s = resync_timeout_s
        self.modulo = modulo
        self.last_counter: int | None = None
        self.last_time_s: float | None = None

    def classify(self, counter: int, now_s: float) -> Reason:
        """DECODED for a new counter, else DUPLICATE or OUT_OF_ORDER; does not change state."""
        if self.last_counter is None or now_s - self.last_time_s > self.resync_timeout_s:
            return Reason.DECODED
        delta = serial_delta(counter, self.last_counter, self.modulo)
        if delta == 0:
            return Reason.DUPLICATE
        return Reason.DECODED if delta > 0 else Reason.OUT_OF_ORDER

    def accept(self, counter: int, now_s: float) -> None:
        self.last_counter = counter
        self.last_time_s = now_s

    def check(self, counter: int, now_s: float) -> Reason:
        """Classify and, when new, accept ``counter``."""
        reason = self.classify(counter, now_s)
        if reason is Reason.DECODED:
            self.accept(counter, now_s)
        return reason


class GroupAssembler(Generic[T]):
    """Assemble ``n_parts`` frames that share one counter into one sample.

    ``add`` returns the outcome of the part and, when it completes the
    group, the parts in order. A group that a newer counter replaces before
    it is complete is dropped and counted in ``incomplete``.
    """

    __slots__ = ("n_parts", "max_span_s", "counter", "first_time_s", "parts", "delivered", "incomplete")

    def __init__(self, n_parts: int, max_span_s: float) -> None:
        self.n_parts = n_parts
        self.max_span_s = max_span_s
        self.counter: int | None = None
        self.first_time_s = 0.0
        self.parts: list[T | None] = [None] * n_parts
        self.delivered = False
        self.incomplete = 0

    def _start(self, counter: int, now_s: float) -> None:
        if self.counter is not None and not self.delivered and any(p is not None for p in self.parts):
            self.incomplete += 1
        self.counter = counter
        self.first_time_s = now_s
        self.parts = [None] * self.n_parts
        self.delivered = False

    def add(self, index: int, counter: int, part: T, now_s: float) -> tuple[Reason, Sequence[T] | None]:
        if self.counter is None:
            self._start(counter, now_s)
        delta = serial_delta(counter, self.counter, COUNTER_MODULO)
        if delta > 0:
            self._start(counter, now_s)
        elif delta < 0:
            return Reason.OUT_OF_ORDER, None
        if self.delivered or self.parts[index] is not None:
            return Reason.DUPLICATE, None
        if now_s - self.first_time_s > self.max_span_s:
            return Reason.STALE, None
        self.parts[index] = part
        if all(p is not None for p in self.parts):
            self.delivered = True
            return Reason.DECODED, tuple(self.parts)  # type: ignore[arg-type]
        return Reason.DECODED, None

"""Outcomes of handing one received frame to a Swarmlink receiver.

A receiver classifies every frame into exactly one outcome and counts it;
only ``DECODED`` frames are ever applied. Checks run in this order
(the first that fails names the reason), as libcanard's receiver does:

1. ``UNKNOWN_ID``   id not in the plan, extended id, remote or error frame
2. ``WRONG_LENGTH`` data length differs from the kind's DLC
3. ``CORRUPT``      CRC-8 mismatch
4. ``OUT_OF_RANGE`` CRC good, but a value outside its valid range (raw value
   beyond full scale, quaternion norm off, thrust above T_m, TICK's CNT not
   equal to its tick mod 16, an unknown enum value)
5. ``IGNORED``      valid, but not addressed to this receiver (not an error)
6. ``DUPLICATE``    same counter as the frame already accepted on this stream
7. ``OUT_OF_ORDER`` counter behind the stream, or a setpoint part ahead of its TICK
8. ``STALE``        older than the freshness bound (see the specification)

``INCOMPLETE`` counts multi-frame groups (setpoint, telemetry) that were
abandoned because a part never arrived; their parts were counted
``DECODED`` on arrival but the group is never delivered.
"""
from __future__ import annotations

import enum
from collections import Counter


class Reason(str, enum.Enum):
    """Outcome of one received frame (or, for INCOMPLETE, of one group)."""

    DECODED = "decoded"
    IGNORED = "ignored"
    UNKNOWN_ID = "unknown_id"
    WRONG_LENGTH = "wrong_length"
    CORRUPT = "corrupt"
    OUT_OF_RANGE = "out_of_range"
    DUPLICATE = "duplicate"
    OUT_OF_ORDER = "out_of_order"
    STALE = "stale"
    INCOMPLETE = "incomplete"


REJECTIONS = (Reason.UNKNOWN_ID, Reason.WRONG_LENGTH, Reason.CORRUPT, Reason.OUT_OF_RANGE,
              Reason.DUPLICATE, Reason.OUT_OF_ORDER, Reason.STALE)
"""Per-frame rejection reasons (a rejected frame is never applied)."""


class RejectedFrame(Exception):
    """Raised by the stateless decoder; ``reason`` says why, ``detail`` what."""

    def __init__(self, reason: Reason, detail: str) -> None:
        super().__init__(f"{reason.value}: {detail}")
        self.reason = reason
        self.detail = detail


def new_counters() -> Counter[str]:
    """A counter with every outcome present (zero), keyed by Reason.value."""
    return Counter({reason.value: 0 for reason in Reason})

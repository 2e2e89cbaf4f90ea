"""Swarmlink's sequence checks at their edges: the resync timeout, the assembly span, incomplete groups counted."""
from __future__ import annotations

from mavts_swarmlink.integrity import GroupAssembler, StreamSequence
from mavts_swarmlink.reasons import Reason


def test_the_resync_timeout_is_measured_from_the_last_accepted_frame() -> None:
    seq = StreamSequence(resync_timeout_s=0.5)
    assert seq.check(5, 100.0) is Reason.DECODED
    assert seq.check(4, 100.5) is Reason.OUT_OF_ORDER, "exactly the timeout is not yet silence"
    assert seq.check(5, 100.5) is Reason.DUPLICATE
    assert seq.check(4, 100.5001) is Reason.DECODED, "silent longer than the timeout: any counter again"
    assert seq.last_counter == 4 and seq.last_time_s == 100.5001
    assert seq.check(4, 100.6) is Reason.DUPLICATE and seq.check(5, 100.6) is Reason.DECODED


def test_a_group_is_delivered_whole_within_its_span_and_counted_when_replaced() -> None:
    group: GroupAssembler[str] = GroupAssembler(n_parts=3, max_span_s=0.02)
    assert group.incomplete == 0 and group.first_time_s == 0.0 and not group.delivered
    assert group.add(0, 7, "a", 10.0) == (Reason.DECODED, None)
    assert group.add(2, 7, "c", 10.02) == (Reason.DECODED, None), "exactly the span is in time"
    assert group.add(1, 7, "b", 10.0201) == (Reason.STALE, None)
    assert group.add(0, 8, "a", 11.0) == (Reason.DECODED, None)
    assert group.incomplete == 1, "counter 7 never completed"
    assert group.add(1, 8, "b", 11.001) == (Reason.DECODED, None)
    assert group.add(2, 8, "c", 11.002) == (Reason.DECODED, ("a", "b", "c"))
    assert group.add(2, 8, "c", 11.003) == (Reason.DUPLICATE, None)
    assert group.add(0, 9, "a", 12.0) == (Reason.DECODED, None)
    assert group.incomplete == 1, "a delivered group is not incomplete"
    assert group.add(0, 10, "a", 13.0)[0] is Reason.DECODED
    assert group.incomplete == 2
    assert group.add(1, 9, "b", 13.0) == (Reason.OUT_OF_ORDER, None)


def test_a_fresh_assembler_starts_at_its_first_part_whatever_the_clock() -> None:
    group: GroupAssembler[int] = GroupAssembler(n_parts=2, max_span_s=0.01)
    assert group.add(1, 3, 11, 500.0) == (Reason.DECODED, None)
    assert group.add(0, 3, 10, 500.005) == (Reason.DECODED, (10, 11))
    assert group.incomplete == 0


def test_a_fresh_stream_and_a_fresh_assembler_hold_nothing() -> None:
    """Before any frame: no counter and no time heard, n empty part slots, nothing delivered (a bool)."""
    seq = StreamSequence(resync_timeout_s=0.5)
    assert seq.last_counter is None and seq.last_time_s is None
    group: GroupAssembler[str] = GroupAssembler(n_parts=3, max_span_s=0.02)
    assert group.parts == [None, None, None] and group.delivered is False and group.counter is None


def test_a_started_group_is_not_delivered_until_complete() -> None:
    """``delivered`` is the bool False for every group still being assembled, also after a delivered one."""
    group: GroupAssembler[str] = GroupAssembler(n_parts=2, max_span_s=0.02)
    assert group.add(0, 4, "a", 1.0) == (Reason.DECODED, None)
    assert group.delivered is False and group.parts == ["a", None]
    assert group.add(1, 4, "b", 1.001) == (Reason.DECODED, ("a", "b"))
    assert group.delivered is True
    assert group.add(1, 5, "d", 2.0) == (Reason.DECODED, None)
    assert group.delivered is False and group.parts == [None, "d"]


def test_a_repeated_part_of_an_incomplete_group_is_a_duplicate_and_not_applied() -> None:
    """The second copy of part 0 (same counter) is DUPLICATE; the group delivers the first copy."""
    group: GroupAssembler[str] = GroupAssembler(n_parts=2, max_span_s=0.02)
    assert group.add(0, 7, "first", 3.0) == (Reason.DECODED, None)
    assert group.add(0, 7, "second", 3.001) == (Reason.DUPLICATE, None)
    assert group.add(1, 7, "b", 3.002) == (Reason.DECODED, ("first", "b"))


def test_a_part_exactly_max_span_after_the_first_is_in_time() -> None:
    """Span 0.25 s and times 8.0 s / 8.25 s (exact in binary): elapsed == span is accepted, later is STALE."""
    group: GroupAssembler[str] = GroupAssembler(n_parts=3, max_span_s=0.25)
    assert group.add(0, 1, "a", 8.0) == (Reason.DECODED, None)
    assert group.add(1, 1, "b", 8.25) == (Reason.DECODED, None)
    assert group.add(2, 1, "c", 8.25 + 2.0**-40) == (Reason.STALE, None)

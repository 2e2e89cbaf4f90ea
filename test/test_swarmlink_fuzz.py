"""Property-based fuzz of the Swarmlink receivers (hypothesis, derandomised).

hypothesis draws the batches of :func:`mavts_bringup.faults.can_fuzz.fuzz_batch` (the implementation the
fault row ``can_fuzz`` runs too): legitimate traffic interleaved with random frames, bit-flipped, truncated,
replayed and re-flagged copies, into a vehicle endpoint and a load link. Over all examples at least
100 000 frames. Properties: no exception escapes; every frame gets exactly one outcome; bit-flipped frames
are always `corrupt`; whatever is applied is a valid value (unit quaternion, thrust within T_m, finite
rates); and after the storm a clean stream is accepted again (no state corruption).
"""
from __future__ import annotations

from collections import Counter

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mavts_bringup.faults.can_fuzz import FRAMES_PER_BATCH, FUZZ_BATCHES, fuzz_batch
from mavts_swarmlink.reasons import Reason

TOTAL_FRAMES: list[int] = []
OUTCOMES: Counter[str] = Counter()


@settings(max_examples=FUZZ_BATCHES, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), hostile=st.floats(0.05, 0.95), start_tick=st.integers(0, 65535),
       extra=st.lists(st.tuples(st.integers(0, 0x7FF), st.binary(max_size=8)), max_size=16))
def check_batch(seed: int, hostile: float, start_tick: int, extra: list[tuple[int, bytes]]) -> None:
    batch = fuzz_batch(seed, hostile, start_tick, extra)
    assert not batch.violations, batch.violations
    assert batch.frames >= FRAMES_PER_BATCH and batch.recovered
    OUTCOMES.update(batch.outcomes)
    TOTAL_FRAMES.append(batch.frames)


@pytest.mark.slow  # 100 000 frames through the Python receivers
def test_fuzz_receivers_with_at_least_100000_frames() -> None:
    TOTAL_FRAMES.clear()
    OUTCOMES.clear()
    check_batch()
    assert sum(TOTAL_FRAMES) >= 100_000, sum(TOTAL_FRAMES)
    # The storm reached every outcome (so every check was exercised), and legitimate traffic got through.
    assert all(OUTCOMES[r.value] > 0 for r in Reason), OUTCOMES

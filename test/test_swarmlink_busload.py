"""Bus load: frame bit lengths with stuffing, and the six-vehicle budget."""
from __future__ import annotations

import random

import pytest
from mavts_swarmlink.busload import budget, bus_load, frame_bits, stuff_bit_count, stuffed_length, worst_case_bits
from mavts_swarmlink.protocol import BUS_LOAD_TARGET, FRAME_SPECS, Kind


@pytest.mark.parametrize("dlc, bits", [(0, 55), (1, 65), (2, 75), (4, 95), (7, 125), (8, 135)])
def test_worst_case_lengths_match_the_literature(dlc: int, bits: int) -> None:
    # Davis et al. (2007): 8n + 47 + floor((34 + 8n - 1) / 4) for base-format frames.
    assert worst_case_bits(dlc) == bits


def test_stuffing_rule_on_known_patterns() -> None:
    assert stuff_bit_count([0] * 4) == 0
    assert stuff_bit_count([0] * 5) == 1
    assert stuff_bit_count([0] * 10) == 2          # 00000 s 00000 s
    assert stuff_bit_count([0] * 5 + [1] * 4) == 2  # the stuffed 1 starts a run of five 1s
    assert stuff_bit_count([0, 1] * 20) == 0


def test_frame_bits_layout() -> None:
    bits = frame_bits(0x02F, bytes(4))
    assert len(bits) == 34 + 32
    assert bits[0] == 0 and bits[1:12] == [0, 0, 0, 0, 0, 1, 0, 1, 1, 1, 1]  # SOF, id 0x02F MSB first
    assert bits[15:19] == [0, 1, 0, 0]  # DLC 4


def test_exact_length_never_exceeds_the_worst_case() -> None:
    rng = random.Random(7)
    for _ in range(3000):
        dlc = rng.randint(0, 8)
        frame_id = rng.randrange(0x800)
        data = bytes(rng.choice((0, 0xFF, rng.randrange(256))) for _ in range(dlc))
        exact = stuffed_length(frame_id, data)
        assert 44 + 8 * dlc + 3 <= exact <= worst_case_bits(dlc)


def test_six_vehicle_budget_is_below_target() -> None:
    rows = budget(6)
    by_name = {row.name: row for row in rows}
    assert by_name["SP_ATT"].frames_per_s == 600 and by_name["HEARTBEAT"].frames_per_s == 70
    assert by_name["TM_STATUS"].bits_per_frame == worst_case_bits(FRAME_SPECS[Kind.TM_STATUS].dlc)
    load = bus_load(rows)
    assert load == pytest.approx(0.241)
    assert load <= BUS_LOAD_TARGET
    assert bus_load(budget(6, tick_rate_hz=200.0)) > BUS_LOAD_TARGET  # stated: 200 Hz needs FD or 2 Mbit/s
    with pytest.raises(ValueError, match="n_vehicles"):
        budget(0)

"""Adversarial receiver tests in the style of libcanard's edge cases.

Every rejection reason is produced, counted exactly once, and the rejected
frame is never applied (the vehicle's setpoint and mode, the link's
telemetry, do not change).
"""
from __future__ import annotations

import can
import pytest
from mavts_swarmlink.codec import default_codec
from mavts_swarmlink.crc import frame_crc
from mavts_swarmlink.frames import Setpoint, Telemetry, encode_setpoint, encode_telemetry, encode_tick
from mavts_swarmlink.load_link import LinkConfig, LoadLink
from mavts_swarmlink.protocol import BROADCAST_NODE_ID, FlightMode, Kind, NodeMode, StatusFlag, can_id
from mavts_swarmlink.reasons import Reason
from mavts_swarmlink.vehicle_endpoint import VehicleConfig, VehicleEndpoint

CODEC = default_codec()
GOOD = Setpoint(2, (1.0, 0.0, 0.0, 0.0), (0.1, 0.2, 0.3), 10.0)
OTHER = Setpoint(2, (0.0, 1.0, 0.0, 0.0), (-0.1, -0.2, -0.3), 5.0)
DT = 0.01


def message(frame: tuple[int, bytes], **flags: bool) -> can.Message:
    return can.Message(arbitration_id=frame[0], data=frame[1], is_extended_id=flags.pop("ext", False), **flags)


def with_crc(frame_id: int, data: bytes) -> tuple[int, bytes]:
    """Data with a correct CRC, whatever the payload (to reach the checks after the CRC)."""
    return frame_id, bytes([frame_crc(frame_id, data)]) + data[1:]


class VehicleHarness:
    """A vehicle endpoint fed frames directly, with a clock."""

    def __init__(self, **config: float) -> None:
        self.vehicle = VehicleEndpoint(VehicleConfig(2, **config))
        self.now = 0.0

    def feed(self, frame: tuple[int, bytes], dt: float = 0.0, **flags: bool) -> Reason:
        self.now += dt
        return self.vehicle.handle(message(frame, **flags), self.now)

    def tick(self, tick: int, setpoint: Setpoint = GOOD, dt: float = DT) -> list[Reason]:
        reasons = [self.feed(encode_tick(CODEC, tick), dt)]
        return reasons + [self.feed(f) for f in encode_setpoint(CODEC, setpoint, tick)]


@pytest.fixture
def harness() -> VehicleHarness:
    h = VehicleHarness()
    assert h.tick(100) == [Reason.DECODED] * 3
    assert h.vehicle.last_setpoint is not None and h.vehicle.last_setpoint_tick == 100
    return h


def assert_rejected(h: VehicleHarness, frame: tuple[int, bytes], reason: Reason, **flags: bool) -> None:
    before_counts = dict(h.vehicle.counters)
    before = (h.vehicle.last_setpoint, h.vehicle.last_setpoint_tick, h.vehicle.mode, h.vehicle.flight_mode)
    assert h.feed(frame, **flags) is reason
    after = dict(h.vehicle.counters)
    assert after[reason.value] == before_counts[reason.value] + 1
    assert sum(after.values()) == sum(before_counts.values()) + 1
    assert (h.vehicle.last_setpoint, h.vehicle.last_setpoint_tick, h.vehicle.mode, h.vehicle.flight_mode) == before


def test_unknown_id_frames(harness: VehicleHarness) -> None:
    sp_att = encode_setpoint(CODEC, OTHER, 100)[0]
    assert_rejected(harness, (0x7FF, sp_att[1]), Reason.UNKNOWN_ID)
    assert_rejected(harness, (0x030, sp_att[1]), Reason.UNKNOWN_ID)  # SP_ATT for node 0: not in the plan
    assert_rejected(harness, (0x100, sp_att[1]), Reason.UNKNOWN_ID)  # kind 16 does not exist
    assert_rejected(harness, sp_att, Reason.UNKNOWN_ID, ext=True)
    assert_rejected(harness, (sp_att[0], b""), Reason.UNKNOWN_ID, is_remote_frame=True)
    assert_rejected(harness, (0, b""), Reason.UNKNOWN_ID, is_error_frame=True)


def test_wrong_length_frames(harness: VehicleHarness) -> None:
    frame_id, data = encode_setpoint(CODEC, OTHER, 100)[0]
    for length in (0, 1, 7):
        assert_rejected(harness, (frame_id, data[:length]), Reason.WRONG_LENGTH)
    tick_id, tick_data = encode_tick(CODEC, 101)
    assert_rejected(harness, (tick_id, tick_data + b"\x00\x00\x00\x00"), Reason.WRONG_LENGTH)


def test_corrupt_frames(harness: VehicleHarness) -> None:
    frame_id, data = encode_setpoint(CODEC, OTHER, 100)[1]
    for byte, bit in ((0, 0), (1, 3), (7, 7), (4, 0)):
        flipped = bytearray(data)
        flipped[byte] ^= 1 << bit
        assert_rejected(harness, (frame_id, bytes(flipped)), Reason.CORRUPT)
    # A valid frame of vehicle 3 put under vehicle 2's id: the CRC covers the id.
    other_id, other_data = encode_setpoint(CODEC, Setpoint(3, (1, 0, 0, 0), (0, 0, 0), 1.0), 100)[0]
    assert_rejected(harness, (can_id(Kind.SP_ATT, 2), other_data), Reason.CORRUPT)


def test_out_of_range_frames(harness: VehicleHarness) -> None:
    h = harness
    # Quaternion far from unit norm (the codec alone does not normalise).
    assert_rejected(h, CODEC.encode(Kind.SP_ATT, 2, 4, (0.5, 0.5, 0.0, 0.0)), Reason.OUT_OF_RANGE)
    # Raw value beyond full scale (4095 > 4000) with a good CRC.
    frame_id, data = CODEC.encode(Kind.SP_RATE, 2, 4, (0.0, 0.0, 0.0, 1.0))
    word = int.from_bytes(data, "little") | (0xFFF << 12)
    assert_rejected(h, with_crc(frame_id, word.to_bytes(8, "little")), Reason.OUT_OF_RANGE)
    # Thrust above this vehicle's T_m.
    strict = VehicleHarness(max_thrust_n=20.0)
    strict.tick(100)
    assert_rejected(strict, CODEC.encode(Kind.SP_RATE, 2, 4, (0.0, 0.0, 0.0, 25.0)), Reason.OUT_OF_RANGE)
    # TICK whose CNT is not its tick mod 16.
    assert_rejected(h, CODEC.encode(Kind.TICK, BROADCAST_NODE_ID, 3, (101,)), Reason.OUT_OF_RANGE)
    # Undefined flight mode (7) in a COMMAND.
    frame_id, data = CODEC.encode(Kind.COMMAND, 2, 0, (1, 0))
    assert_rejected(h, with_crc(frame_id, bytes([0, data[1] | 0xE0])), Reason.OUT_OF_RANGE)


def test_duplicates_are_not_applied(harness: VehicleHarness) -> None:
    h = harness
    att, rate = encode_setpoint(CODEC, GOOD, 100)
    assert_rejected(h, att, Reason.DUPLICATE)
    assert_rejected(h, rate, Reason.DUPLICATE)
    assert_rejected(h, encode_tick(CODEC, 100), Reason.DUPLICATE)
    # A different value under the same tick is still a duplicate, never applied.
    assert_rejected(h, encode_setpoint(CODEC, OTHER, 100)[1], Reason.DUPLICATE)
    command = CODEC.encode(Kind.COMMAND, BROADCAST_NODE_ID, 5, (0, FlightMode.HOLD))
    assert h.feed(command) is Reason.DECODED
    assert_rejected(h, command, Reason.DUPLICATE)


def test_out_of_order_frames(harness: VehicleHarness) -> None:
    h = harness
    # A part of tick 101 before TICK 101 (its tick frame is late or lost).
    assert_rejected(h, encode_setpoint(CODEC, OTHER, 101)[0], Reason.OUT_OF_ORDER)
    # An older TICK after a newer one.
    assert_rejected(h, encode_tick(CODEC, 99), Reason.OUT_OF_ORDER)
    # Command counter going backwards.
    assert h.feed(CODEC.encode(Kind.COMMAND, 2, 9, (0, 0))) is Reason.DECODED
    assert_rejected(h, CODEC.encode(Kind.COMMAND, 2, 8, (1, 2)), Reason.OUT_OF_ORDER)
    # Before any TICK at all.
    fresh = VehicleHarness()
    assert_rejected(fresh, encode_setpoint(CODEC, GOOD, 0)[0], Reason.OUT_OF_ORDER)


def test_stale_frames(harness: VehicleHarness) -> None:
    h = harness
    late_att, late_rate = encode_setpoint(CODEC, OTHER, 100)
    assert h.feed(encode_tick(CODEC, 101), DT) is Reason.DECODED
    assert_rejected(h, late_rate, Reason.STALE)  # a part of tick 100 after TICK 101
    assert_rejected(h, late_att, Reason.STALE)
    # A part of the current tick, but more than MAX_SETPOINT_AGE_S after its TICK.
    att, rate = encode_setpoint(CODEC, OTHER, 101)
    assert h.feed(att, 0.001) is Reason.DECODED
    h.now += h.vehicle.config.max_setpoint_age_s
    assert_rejected(h, rate, Reason.STALE)


def test_incomplete_setpoint_is_never_delivered(harness: VehicleHarness) -> None:
    h = harness
    att, rate = encode_setpoint(CODEC, OTHER, 101)
    assert h.feed(encode_tick(CODEC, 101), DT) is Reason.DECODED
    assert h.feed(att) is Reason.DECODED
    assert h.vehicle.last_setpoint == harness.vehicle.last_setpoint and h.vehicle.last_setpoint_tick == 100
    assert h.tick(102)[0] is Reason.DECODED
    assert h.vehicle.counters[Reason.INCOMPLETE.value] == 1
    assert h.feed(rate) is Reason.STALE  # the missing half, too late
    assert h.vehicle.last_setpoint_tick == 102 and h.vehicle.last_setpoint.thrust_n == GOOD.thrust_n


def test_frames_for_other_vehicles_are_ignored(harness: VehicleHarness) -> None:
    h = harness
    for frame in encode_setpoint(CODEC, Setpoint(5, (1, 0, 0, 0), (0, 0, 0), 1.0), 100):
        assert_rejected(h, frame, Reason.IGNORED)
    assert_rejected(h, CODEC.encode(Kind.ESTOP, 3, 0, (0,)), Reason.IGNORED)
    assert h.vehicle.mode == NodeMode.DISARMED


def test_tick_and_counter_wrap_around() -> None:
    h = VehicleHarness()
    ticks = [65530 + i for i in range(6)] + list(range(12))
    for index, tick in enumerate(ticks):
        assert h.tick(tick % 65536) == [Reason.DECODED] * 3, tick
        assert h.vehicle.valid_streak == index + 1  # consecutive across 65535 -> 0
    assert h.vehicle.last_setpoint_tick == 11
    for counter in (13, 14, 15, 0, 1, 2):
        assert h.feed(CODEC.encode(Kind.COMMAND, 2, counter, (0, 1))) is Reason.DECODED
    assert h.feed(CODEC.encode(Kind.COMMAND, 2, 15, (0, 1))) is Reason.OUT_OF_ORDER


def test_stream_resyncs_after_silence() -> None:
    h = VehicleHarness()
    assert h.tick(30000)[0] is Reason.DECODED
    assert h.feed(encode_tick(CODEC, 5), 0.1) is Reason.OUT_OF_ORDER  # sender restarted at 0...
    assert h.feed(encode_tick(CODEC, 6), h.vehicle.config.resync_timeout_s) is Reason.DECODED  # ...resynced


# --------------------------------------------------------------------------- load side
class LinkHarness:
    def __init__(self) -> None:
        self.link = LoadLink(LinkConfig(vehicle_ids=(1, 2)))
        self.now = 0.0

    def feed(self, frame: tuple[int, bytes], dt: float = 0.0) -> Reason:
        self.now += dt
        return self.link.handle(message(frame), self.now)


def telemetry(thrust: float = 10.0, tick: int = 7) -> Telemetry:
    return Telemetry(1, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.1), thrust, StatusFlag.ARMED, FlightMode.FLIGHT, 0.5, tick)


def test_load_link_telemetry_whole_or_not_at_all() -> None:
    h = LinkHarness()
    frames = encode_telemetry(CODEC, telemetry(), 3)
    assert [h.feed(f, 0.001) for f in frames] == [Reason.DECODED] * 3
    first = h.link.vehicles[1].telemetry
    assert first is not None and first.thrust_n == 10.0 and first.setpoint_tick == 7
    assert first.status == StatusFlag.ARMED and first.flight_mode == FlightMode.FLIGHT
    # Duplicates of a delivered sample.
    assert h.feed(frames[2]) is Reason.DUPLICATE
    # Sample 4 loses its TM_STATUS; sample 5 replaces it: incomplete, never delivered.
    partial = encode_telemetry(CODEC, telemetry(thrust=20.0), 4)
    assert [h.feed(f) for f in partial[:2]] == [Reason.DECODED] * 2
    assert h.link.vehicles[1].telemetry is first
    assert [h.feed(f, 0.001) for f in encode_telemetry(CODEC, telemetry(thrust=30.0), 5)] == [Reason.DECODED] * 3
    assert h.link.vehicles[1].counters[Reason.INCOMPLETE.value] == 1
    assert h.link.vehicles[1].telemetry.thrust_n == 30.0
    # The late TM_STATUS of sample 4: behind the sample being assembled.
    assert h.feed(partial[2]) is Reason.OUT_OF_ORDER
    assert h.link.vehicles[1].telemetry.thrust_n == 30.0


def test_load_link_stale_and_rejected_telemetry() -> None:
    h = LinkHarness()
    frames = encode_telemetry(CODEC, telemetry(), 0)
    assert h.feed(frames[0]) is Reason.DECODED
    assert h.feed(frames[1], h.link.config.max_telemetry_span_s + 0.001) is Reason.STALE
    assert h.link.vehicles[1].telemetry is None
    corrupt = bytearray(frames[2][1])
    corrupt[3] ^= 0x10
    assert h.feed((frames[2][0], bytes(corrupt))) is Reason.CORRUPT
    assert h.feed((0x05F, frames[0][1])) is Reason.UNKNOWN_ID  # TM_ATT from node 15
    assert h.feed((frames[0][0], frames[0][1][:6])) is Reason.WRONG_LENGTH
    assert h.feed(CODEC.encode(Kind.TM_ATT, 1, 1, (0.9, 0.0, 0.0, 0.0))) is Reason.OUT_OF_RANGE
    assert h.feed(encode_telemetry(CODEC, Telemetry(3, (1, 0, 0, 0), (0, 0, 0), 1.0, StatusFlag(0),
                                                    FlightMode.IDLE, 0.0, 0), 0)[0]) is Reason.IGNORED
    counts = h.link.vehicles[1].counters
    assert (counts["stale"], counts["corrupt"], counts["wrong_length"], counts["out_of_range"]) == (1, 1, 1, 1)
    assert h.link.counters["unknown_id"] == 1 and h.link.counters["ignored"] == 1
    assert h.link.vehicles[1].telemetry is None


def test_checks_run_in_the_stated_order(harness: VehicleHarness) -> None:
    """The first failing check names the reason (reasons.py, specification section 4)."""
    h = harness
    att = encode_setpoint(CODEC, GOOD, 100)[0]
    # Wrong length beats a bad CRC; a bad CRC beats an out-of-range value.
    assert_rejected(h, (att[0], att[1][:5]), Reason.WRONG_LENGTH)
    bad_norm = CODEC.encode(Kind.SP_ATT, 2, 4, (0.5, 0.5, 0.0, 0.0))
    assert_rejected(h, (bad_norm[0], bytes([bad_norm[1][0] ^ 0xFF]) + bad_norm[1][1:]), Reason.CORRUPT)
    # Out of range beats "not for me".
    assert_rejected(h, CODEC.encode(Kind.SP_ATT, 5, 4, (0.5, 0.5, 0.0, 0.0)), Reason.OUT_OF_RANGE)
    # Duplicate beats stale: the same part again, long after its TICK.
    h.now += 1.0
    assert_rejected(h, att, Reason.DUPLICATE)

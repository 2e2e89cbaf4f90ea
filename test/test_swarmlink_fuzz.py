"""Property-based fuzz of the Swarmlink receivers (hypothesis, derandomised).

Each example drives a vehicle endpoint and a load link with a batch of
frames: legitimate traffic interleaved with random frames, bit-flipped,
truncated, replayed and re-flagged copies. Over all examples at least
100 000 frames. Properties: no exception escapes; every frame gets exactly
one outcome; bit-flipped frames are always `corrupt`; whatever is applied is
a valid value (unit quaternion, thrust within T_m, finite rates); and after
the storm a clean stream is accepted again (no state corruption).
"""
from __future__ import annotations

import math
import random
from collections import Counter

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mavts_swarmlink.codec import default_codec
from mavts_swarmlink.frames import Setpoint, Telemetry, encode_setpoint, encode_telemetry, encode_tick
from mavts_swarmlink.load_link import LinkConfig, LoadLink
from mavts_swarmlink.protocol import BODY_RATE_FULL_SCALE_RAD_S, RECOVERY_TICKS, FlightMode, Kind, NodeMode, StatusFlag
from mavts_swarmlink.reasons import Reason
from mavts_swarmlink.vehicle_endpoint import VehicleConfig, VehicleEndpoint

CODEC = default_codec()
VEHICLE = 2
MAX_THRUST_N = 20.0
FRAMES_PER_EXAMPLE = 480
EXAMPLES = 220
TOTAL_FRAMES: list[int] = []
OUTCOMES: Counter[str] = Counter()
FRAME_COUNTED = tuple(r.value for r in Reason if r is not Reason.INCOMPLETE)


def random_setpoint(rng: random.Random, vehicle_id: int) -> Setpoint:
    q = [rng.gauss(0.0, 1.0) for _ in range(4)]
    norm = math.sqrt(sum(c * c for c in q))
    return Setpoint(vehicle_id, tuple(c / norm for c in q), tuple(rng.uniform(-16, 16) for _ in range(3)),
                    rng.uniform(0.0, MAX_THRUST_N))


def legit_stream(rng: random.Random, start_tick: int):
    """Endless legitimate downlink and uplink frames (TICK, setpoints of vehicles 1..3, telemetry of 1)."""
    tick = start_tick
    sample = 0
    while True:
        yield encode_tick(CODEC, tick)
        for vehicle_id in (1, 2, 3):
            yield from encode_setpoint(CODEC, random_setpoint(rng, vehicle_id), tick, MAX_THRUST_N)
        if tick % 4 == 0:
            sp = random_setpoint(rng, 1)
            yield from encode_telemetry(CODEC, Telemetry(1, sp.quaternion_wxyz, sp.body_rate_rad_s, sp.thrust_n,
                                                         StatusFlag(rng.randrange(64)), FlightMode.FLIGHT,
                                                         rng.uniform(-30, 30), tick), sample)
            sample = (sample + 1) % 16
        if tick % 10 == 0:
            yield CODEC.encode(Kind.HEARTBEAT, 1, (tick // 10) % 16, (0, int(NodeMode.ARMED), tick // 100))
        tick = (tick + 1) % 65536


def mutate(rng: random.Random, frame: tuple[int, bytes], history: list[tuple[int, bytes]]) -> tuple[can.Message, bool]:
    """A hostile variant of ``frame``; the flag says it must be rejected as corrupt."""
    frame_id, data = frame
    choice = rng.randrange(8)
    if choice == 0:  # 1 to 3 bit flips in the data (CRC byte included)
        word = int.from_bytes(data, "little")
        for bit in rng.sample(range(8 * len(data)), rng.randint(1, 3)):
            word ^= 1 << bit
        return can.Message(arbitration_id=frame_id, data=word.to_bytes(len(data), "little"),
                           is_extended_id=False), True
    if choice == 1:  # random id and random bytes
        return can.Message(arbitration_id=rng.randrange(0x800), is_extended_id=False,
                           data=bytes(rng.randrange(256) for _ in range(rng.randint(0, 8)))), False
    if choice == 2:  # a valid id with random bytes of its length
        return can.Message(arbitration_id=frame_id, data=bytes(rng.randrange(256) for _ in data),
                           is_extended_id=False), False
    if choice == 3:  # truncated or padded
        pad = bytes(rng.randint(1, max(1, 8 - len(data))))
        cut = data[:rng.randrange(len(data))] if rng.random() < 0.5 else data + pad
        return can.Message(arbitration_id=frame_id, data=cut[:8], is_extended_id=False), False
    if choice == 4 and history:  # replay of an older legitimate frame
        old_id, old_data = rng.choice(history)
        return can.Message(arbitration_id=old_id, data=old_data, is_extended_id=False), False
    if choice == 5:  # extended / remote / error flags on a valid frame
        flag = rng.choice(["is_extended_id", "is_remote_frame", "is_error_frame"])
        return can.Message(arbitration_id=frame_id, data=data if flag != "is_remote_frame" else b"",
                           **{"is_extended_id": False, flag: True}), False
    if choice == 6:  # random 29-bit id
        return can.Message(arbitration_id=rng.randrange(1 << 29), data=data, is_extended_id=True), False
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False), False  # duplicate


def applied_setpoint_is_valid(vehicle: VehicleEndpoint) -> bool:
    setpoint = vehicle.last_setpoint
    if setpoint is None:
        return True
    norm = math.sqrt(sum(c * c for c in setpoint.quaternion_wxyz))
    return (setpoint.vehicle_id == VEHICLE and abs(norm - 1.0) < 1e-9
            and 0.0 <= setpoint.thrust_n <= MAX_THRUST_N + 0.0025
            and all(math.isfinite(w) and abs(w) <= BODY_RATE_FULL_SCALE_RAD_S for w in setpoint.body_rate_rad_s))


def counted(counters) -> int:
    return sum(counters[name] for name in FRAME_COUNTED)


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), hostile=st.floats(0.05, 0.95), start_tick=st.integers(0, 65535),
       extra=st.lists(st.tuples(st.integers(0, 0x7FF), st.binary(max_size=8)), max_size=16))
def fuzz_batch(seed: int, hostile: float, start_tick: int, extra: list[tuple[int, bytes]]) -> None:
    rng = random.Random(seed)
    vehicle = VehicleEndpoint(VehicleConfig(VEHICLE, max_thrust_n=MAX_THRUST_N))
    link = LoadLink(LinkConfig(vehicle_ids=(1, 2, 3), max_thrust_n=MAX_THRUST_N))
    stream = legit_stream(rng, start_tick)
    history: list[tuple[int, bytes]] = []
    now = 0.0
    frames = 0
    link_frames = 0
    messages = [(can.Message(arbitration_id=i, data=d, is_extended_id=False), False) for i, d in extra]
    while frames < FRAMES_PER_EXAMPLE:
        if messages:
            message, must_be_corrupt = messages.pop()
        elif rng.random() < hostile:
            message, must_be_corrupt = mutate(rng, next(stream), history)
        else:
            frame = next(stream)
            history = (history + [frame])[-64:]
            message, must_be_corrupt = can.Message(arbitration_id=frame[0], data=frame[1], is_extended_id=False), False
        now += rng.choice((0.0, 0.0005, 0.001, 0.003, 0.03))
        for endpoint in (vehicle, link):
            reason = endpoint.handle(message, now)
            assert isinstance(reason, Reason)
            if must_be_corrupt:
                assert reason is Reason.CORRUPT
        if rng.random() < 0.05:
            vehicle.output(now)
            link.update(now)
        if rng.random() < 0.01:  # commands too, so the state machine is exercised
            vehicle.handle(can.Message(arbitration_id=0x01F, is_extended_id=False, data=CODEC.encode(
                Kind.COMMAND, 15, rng.randrange(16), (rng.randrange(2), rng.randrange(5)))[1]), now)
            frames += 1
        frames += 1
        link_frames += 1
        assert applied_setpoint_is_valid(vehicle)
    assert counted(vehicle.counters) == frames
    assert counted(link.counters) == link_frames
    OUTCOMES.update(vehicle.counters)
    # No state corruption: after a silence, a clean stream is accepted and applied.
    now += 1.0
    vehicle.handle(can.Message(arbitration_id=0x01F, is_extended_id=False,
                               data=CODEC.encode(Kind.COMMAND, 15, 0, (0, 0))[1]), now)
    tick = rng.randrange(65536)
    for step in range(RECOVERY_TICKS + 1):
        now += 0.01
        sent = random_setpoint(rng, VEHICLE)
        assert vehicle.handle(can.Message(arbitration_id=0x02F, data=encode_tick(CODEC, tick)[1],
                                          is_extended_id=False), now) is Reason.DECODED
        for frame_id, data in encode_setpoint(CODEC, sent, tick, MAX_THRUST_N):
            assert vehicle.handle(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False),
                                  now) is Reason.DECODED
        assert vehicle.last_setpoint_tick == tick and abs(vehicle.last_setpoint.thrust_n - sent.thrust_n) <= 0.0025
        tick = (tick + 1) % 65536
    assert vehicle.valid_streak == RECOVERY_TICKS + 1
    TOTAL_FRAMES.append(frames)


@pytest.mark.slow  # 100 000 frames through the Python receivers
def test_fuzz_receivers_with_at_least_100000_frames() -> None:
    TOTAL_FRAMES.clear()
    OUTCOMES.clear()
    fuzz_batch()
    assert sum(TOTAL_FRAMES) >= 100_000, sum(TOTAL_FRAMES)
    # The storm reached every outcome (so every check was exercised), and legitimate traffic got through.
    assert all(OUTCOMES[r.value] > 0 for r in Reason), OUTCOMES

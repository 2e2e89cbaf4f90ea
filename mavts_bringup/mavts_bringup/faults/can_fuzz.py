"""Fuzz of the Swarmlink receivers: random and mutated frames into a vehicle endpoint and a load link.

One batch (:func:`fuzz_batch`) drives both receivers with legitimate traffic (ticks, setpoints of vehicles
1..3, telemetry and heartbeats of vehicle 1) interleaved with hostile frames: bit-flipped, random ids and
bytes, valid ids with random bytes, truncated or padded, replays of older frames, extended/remote/error
flags, random 29-bit ids, duplicates, and now and then a random COMMAND. It checks, per frame, that no
exception escapes, that the outcome is a :class:`~mavts_swarmlink.reasons.Reason`, that a bit-flipped frame
is ``corrupt``, and that the applied setpoint is valid; per batch, that every frame was counted exactly
once and that afterwards a clean stream is accepted and applied again (no state corruption).

``test/test_swarmlink_fuzz.py`` draws the batches with hypothesis; the fault row ``can_fuzz``
(:func:`run_fuzz`) draws them from one seeded RNG. Both run this code.
"""
from __future__ import annotations

import math
import random
from collections import Counter
from dataclasses import dataclass, field
from typing import Iterator

import can
from mavts_swarmlink.codec import default_codec
from mavts_swarmlink.frames import Setpoint, Telemetry, encode_setpoint, encode_telemetry, encode_tick
from mavts_swarmlink.load_link import LinkConfig, LoadLink
from mavts_swarmlink.protocol import BODY_RATE_FULL_SCALE_RAD_S, RECOVERY_TICKS, FlightMode, Kind, NodeMode, StatusFlag
from mavts_swarmlink.reasons import Reason
from mavts_swarmlink.vehicle_endpoint import VehicleConfig, VehicleEndpoint

CODEC = default_codec()
VEHICLE = 2
MAX_THRUST_N = 20.0
FRAMES_PER_BATCH = 480
FUZZ_BATCHES = 220
"""220 batches of 480 frames: 105 600 frames (plus the commands) into each receiver."""
FRAME_COUNTED = tuple(r.value for r in Reason if r is not Reason.INCOMPLETE)
Frame = tuple[int, bytes]


def random_setpoint(rng: random.Random, vehicle_id: int) -> Setpoint:
    q = [rng.gauss(0.0, 1.0) for _ in range(4)]
    norm = math.sqrt(sum(c * c for c in q))
    return Setpoint(vehicle_id, tuple(c / norm for c in q), tuple(rng.uniform(-16, 16) for _ in range(3)),
                    rng.uniform(0.0, MAX_THRUST_N))


def legit_stream(rng: random.Random, start_tick: int) -> Iterator[Frame]:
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


def _message(frame_id: int, data: bytes, **flags: bool) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, **{"is_extended_id": False, **flags})


def mutate(rng: random.Random, frame: Frame, history: list[Frame]) -> tuple[can.Message, bool]:
    """A hostile variant of ``frame``; the flag says it must be rejected as corrupt."""
    frame_id, data = frame
    choice = rng.randrange(8)
    if choice == 0:  # 1 to 3 bit flips in the data (CRC byte included)
        word = int.from_bytes(data, "little")
        for bit in rng.sample(range(8 * len(data)), rng.randint(1, 3)):
            word ^= 1 << bit
        return _message(frame_id, word.to_bytes(len(data), "little")), True
    if choice == 1:  # random id and random bytes
        return _message(rng.randrange(0x800), bytes(rng.randrange(256) for _ in range(rng.randint(0, 8)))), False
    if choice == 2:  # a valid id with random bytes of its length
        return _message(frame_id, bytes(rng.randrange(256) for _ in data)), False
    if choice == 3:  # truncated or padded
        pad = bytes(rng.randint(1, max(1, 8 - len(data))))
        cut = data[:rng.randrange(len(data))] if rng.random() < 0.5 else data + pad
        return _message(frame_id, cut[:8]), False
    if choice == 4 and history:  # replay of an older legitimate frame
        return _message(*rng.choice(history)), False
    if choice == 5:  # extended / remote / error flags on a valid frame
        flag = rng.choice(["is_extended_id", "is_remote_frame", "is_error_frame"])
        return _message(frame_id, data if flag != "is_remote_frame" else b"", **{flag: True}), False
    if choice == 6:  # random 29-bit id
        return _message(rng.randrange(1 << 29), data, is_extended_id=True), False
    return _message(frame_id, data), False  # duplicate


def setpoint_problem(vehicle: VehicleEndpoint) -> str | None:
    """Why the vehicle's applied setpoint is invalid, or None."""
    setpoint = vehicle.last_setpoint
    if setpoint is None:
        return None
    norm = math.sqrt(sum(c * c for c in setpoint.quaternion_wxyz))
    if (setpoint.vehicle_id == VEHICLE and abs(norm - 1.0) < 1e-9
            and 0.0 <= setpoint.thrust_n <= MAX_THRUST_N + 0.0025
            and all(math.isfinite(w) and abs(w) <= BODY_RATE_FULL_SCALE_RAD_S for w in setpoint.body_rate_rad_s)):
        return None
    return f"applied an invalid setpoint {setpoint}"


@dataclass
class FuzzBatch:
    """What one batch showed."""

    frames: int = 0
    """Frames handed to the vehicle endpoint (the load link gets the same minus the commands)."""
    outcomes: Counter[str] = field(default_factory=Counter)
    """The vehicle endpoint's counters by reason."""
    link_outcomes: Counter[str] = field(default_factory=Counter)
    violations: list[str] = field(default_factory=list)
    recovered: bool = False


def _violate(batch: FuzzBatch, text: str) -> None:
    if len(batch.violations) < 5:
        batch.violations.append(text)


def _clean_stream_applies(rng: random.Random, vehicle: VehicleEndpoint, now: float, batch: FuzzBatch) -> bool:
    """After a silence, RECOVERY_TICKS + 1 clean ticks are each accepted and applied."""
    now += 1.0
    vehicle.handle(_message(0x01F, CODEC.encode(Kind.COMMAND, 15, 0, (0, 0))[1]), now)
    tick = rng.randrange(65536)
    for _ in range(RECOVERY_TICKS + 1):
        now += 0.01
        sent = random_setpoint(rng, VEHICLE)
        frames = [encode_tick(CODEC, tick), *encode_setpoint(CODEC, sent, tick, MAX_THRUST_N)]
        reasons = [vehicle.handle(_message(*frame), now) for frame in frames]
        if reasons != [Reason.DECODED] * len(frames):
            _violate(batch, f"clean tick {tick} got {[r.value for r in reasons]}")
            return False
        if vehicle.last_setpoint_tick != tick or abs(vehicle.last_setpoint.thrust_n - sent.thrust_n) > 0.0025:
            _violate(batch, f"clean tick {tick} not applied")
            return False
        tick = (tick + 1) % 65536
    return vehicle.valid_streak == RECOVERY_TICKS + 1


def fuzz_batch(seed: int, hostile: float, start_tick: int, extra: list[Frame],
               frames_per_batch: int = FRAMES_PER_BATCH) -> FuzzBatch:
    """One batch: ``extra`` frames first, then legitimate traffic with a ``hostile`` fraction mutated."""
    rng = random.Random(seed)
    vehicle = VehicleEndpoint(VehicleConfig(VEHICLE, max_thrust_n=MAX_THRUST_N))
    link = LoadLink(LinkConfig(vehicle_ids=(1, 2, 3), max_thrust_n=MAX_THRUST_N))
    stream = legit_stream(rng, start_tick)
    history: list[Frame] = []
    batch = FuzzBatch()
    now = 0.0
    link_frames = 0
    messages = [(_message(i, d), False) for i, d in extra]
    while batch.frames < frames_per_batch:
        if messages:
            message, must_be_corrupt = messages.pop()
        elif rng.random() < hostile:
            message, must_be_corrupt = mutate(rng, next(stream), history)
        else:
            frame = next(stream)
            history = (history + [frame])[-64:]
            message, must_be_corrupt = _message(*frame), False
        now += rng.choice((0.0, 0.0005, 0.001, 0.003, 0.03))
        for endpoint in (vehicle, link):
            reason = endpoint.handle(message, now)
            if not isinstance(reason, Reason):
                _violate(batch, f"outcome {reason!r} is not a Reason")
            elif must_be_corrupt and reason is not Reason.CORRUPT:
                _violate(batch, f"bit-flipped frame 0x{message.arbitration_id:03X} {message.data.hex()} "
                                f"counted {reason.value}")
        if rng.random() < 0.05:
            vehicle.output(now)
            link.update(now)
        if rng.random() < 0.01:  # commands too, so the state machine is exercised
            vehicle.handle(_message(0x01F, CODEC.encode(Kind.COMMAND, 15, rng.randrange(16),
                                                        (rng.randrange(2), rng.randrange(5)))[1]), now)
            batch.frames += 1
        batch.frames += 1
        link_frames += 1
        problem = setpoint_problem(vehicle)
        if problem:
            _violate(batch, problem)
    for endpoint, expected in ((vehicle, batch.frames), (link, link_frames)):
        counted = sum(endpoint.counters[name] for name in FRAME_COUNTED)
        if counted != expected:
            _violate(batch, f"{type(endpoint).__name__} counted {counted} of {expected} frames")
    batch.outcomes.update(vehicle.counters)
    batch.link_outcomes.update(link.counters)
    batch.recovered = _clean_stream_applies(rng, vehicle, now, batch)
    return batch


@dataclass
class FuzzReport:
    """A whole fuzz run."""

    seed: int
    batches: int = 0
    frames: int = 0
    recovered: int = 0
    outcomes: Counter[str] = field(default_factory=Counter)
    violations: list[str] = field(default_factory=list)

    def add(self, batch: FuzzBatch) -> None:
        self.batches += 1
        self.frames += batch.frames
        self.recovered += batch.recovered
        self.outcomes.update(batch.outcomes)
        self.violations += batch.violations[:max(0, 10 - len(self.violations))]

    @property
    def every_outcome_seen(self) -> bool:
        return all(self.outcomes[r.value] > 0 for r in Reason)

    @property
    def rejected(self) -> int:
        return sum(v for k, v in self.outcomes.items() if k not in (Reason.DECODED.value, Reason.IGNORED.value))

    @property
    def hostile_counted(self) -> bool:
        return self.rejected > 0

    def summary(self) -> str:
        """One line for the table."""
        held = "no violation" if not self.violations else self.violations[0]
        return (f"{self.frames} frames into each receiver, {self.rejected} rejected by the vehicle; {held}; "
                f"clean stream applied after {self.recovered}/{self.batches} batches")

    def text(self) -> str:
        outcomes = ", ".join(f"{r.value} {self.outcomes[r.value]}" for r in Reason)
        held = "no violation" if not self.violations else "; ".join(self.violations[:3])
        return (f"{self.frames} frames in {self.batches} batches (seed {self.seed}), vehicle outcomes: {outcomes}; "
                f"{held}; clean stream applied after {self.recovered}/{self.batches} batches")


def run_fuzz(seed: int, batches: int = FUZZ_BATCHES) -> FuzzReport:
    """``batches`` batches with parameters drawn from ``random.Random(seed)``."""
    rng = random.Random(seed)
    report = FuzzReport(seed)
    for _ in range(batches):
        extra = [(rng.randrange(0x800), bytes(rng.randrange(256) for _ in range(rng.randint(0, 8))))
                 for _ in range(rng.randint(0, 16))]
        report.add(fuzz_batch(rng.randrange(2**32), rng.uniform(0.05, 0.95), rng.randrange(65536), extra))
    return report

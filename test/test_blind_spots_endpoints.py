"""The endpoints where the rig tests do not look, with frames handed in directly at chosen times [s]:
the receive loop (frame limit and count, the clock a frame is judged by, receive errors, the state
``poll`` leaves behind); the load link's per-vehicle heartbeats, telemetry, counters and refused
frames. The vehicle endpoint's own decisions are in ``test_blind_spots_vehicle_endpoint``, which
uses the frame helpers defined here."""
from __future__ import annotations

import itertools
import time

import can
import pytest
from mavts_swarmlink.codec import default_codec
from mavts_swarmlink.frames import Heartbeat, encode_heartbeat
from mavts_swarmlink.load_link import LinkConfig, LoadLink
from mavts_swarmlink.protocol import LOAD_NODE_ID, Health, NodeMode
from mavts_swarmlink.reasons import Reason
from mavts_swarmlink.vehicle_endpoint import VehicleConfig, VehicleEndpoint

_channels = itertools.count()


def heartbeat(counter: int, timestamp_s: float) -> can.Message:
    """A load heartbeat with python-can's wall-clock ``timestamp``."""
    load = Heartbeat(LOAD_NODE_ID, Health.NOMINAL, NodeMode.ARMED, 7)
    arbitration_id, data = encode_heartbeat(default_codec(), load, counter)
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False, timestamp=timestamp_s)


class QueueBus(can.BusABC):
    """A bus that hands out the messages it was given, then raises ``errors`` receive errors, then nothing."""

    def __init__(self, messages: list[can.Message], errors: int = 0) -> None:
        super().__init__(channel=f"queue-{next(_channels)}")
        self.messages, self.errors = list(messages), errors

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def _recv_internal(self, timeout: float | None):
        if self.messages:
            return self.messages.pop(0), False
        if self.errors:
            self.errors -= 1
            raise can.CanOperationError("Failed to receive: No such device", 19)
        return None, False


def test_receive_all_handles_at_most_max_frames_and_counts_them() -> None:
    now = time.monotonic()
    bus = QueueBus([heartbeat(k, time.time()) for k in range(5)])
    try:
        vehicle = VehicleEndpoint(VehicleConfig(1), bus=bus)
        assert vehicle.receive_all(now, 3) == 3 and len(bus.messages) == 2
        assert vehicle.counters[Reason.DECODED.value] == 3
        assert vehicle.receive_all(now, 10) == 2 and vehicle.receive_all(now, 10) == 0
    finally:
        bus.shutdown()


def test_each_receive_error_is_counted_and_the_count_is_returned() -> None:
    bus = QueueBus([heartbeat(0, time.time())], errors=2)
    try:
        vehicle = VehicleEndpoint(VehicleConfig(1), bus=bus)
        assert vehicle.receive_all(time.monotonic(), 10) == 1 and vehicle.rx_errors == 1
        assert vehicle.receive_all(time.monotonic(), 10) == 0 and vehicle.rx_errors == 2
    finally:
        bus.shutdown()


@pytest.fixture
def frozen_clocks(monkeypatch: pytest.MonkeyPatch) -> tuple[float, float]:
    """The endpoints' clocks held still: wall 1000.0 s, monotonic 10.0 s (bus stamps are wall time)."""
    from types import SimpleNamespace

    from mavts_swarmlink import endpoint_base
    monkeypatch.setattr(endpoint_base, "time", SimpleNamespace(time=lambda: 1000.0, monotonic=lambda: 10.0))
    return 1000.0, 10.0


@pytest.mark.parametrize("rx_timestamps", [False, True])
def test_a_frame_is_judged_at_now_unless_its_receive_time_is_asked_for(rx_timestamps: bool,
                                                                       frozen_clocks: tuple[float, float]) -> None:
    """A heartbeat stamped 0.25 s before the poll: at its receive time with ``rx_timestamps``, else at now."""
    wall, now = frozen_clocks
    bus = QueueBus([heartbeat(0, wall - 0.25)])
    try:
        vehicle = VehicleEndpoint(VehicleConfig(1), bus=bus)
        assert vehicle.poll(now, rx_timestamps=rx_timestamps) == []
        assert vehicle.load_heartbeat_time_s == (now - 0.25 if rx_timestamps else now)
    finally:
        bus.shutdown()


def test_after_poll_a_frame_handled_directly_is_not_collected() -> None:
    bus = QueueBus([heartbeat(0, time.time())])
    try:
        link = LoadLink(bus=bus)
        vehicle = VehicleEndpoint(VehicleConfig(1), bus=bus)
        assert vehicle.poll(time.monotonic()) == []
        assert vehicle.handle(heartbeat(1, time.time()), time.monotonic()) == Reason.DECODED
        assert link.poll(time.monotonic()) == []
    finally:
        bus.shutdown()


def test_an_endpoint_without_a_bus_says_to_hand_it_frames() -> None:
    with pytest.raises(RuntimeError, match=r"this endpoint has no bus: call handle\(\) with each received frame"):
        VehicleEndpoint(VehicleConfig(1)).receive_all(0.0, 10)


def test_the_failsafe_setpoint_before_any_setpoint_without_and_with_the_descent() -> None:
    """Each branch of ``failsafe_setpoint``, every field of its answer against what the descent gives."""
    from mavts_swarmlink.failsafe_descent import FailsafeDescent
    from mavts_swarmlink.frames import Setpoint
    from mavts_swarmlink.protocol import FAILSAFE_THRUST_FRACTION
    from mavts_swarmlink.vehicle_endpoint import level_quaternion

    config = VehicleConfig(3)
    vehicle = VehicleEndpoint(config)
    assert vehicle.failsafe_setpoint(1.0) == Setpoint(3, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    tilted_yawed = (0.8, 0.1, -0.1, 0.58)
    vehicle.last_setpoint = Setpoint(3, tilted_yawed, (0.1, 0.2, 0.3), 20.0)
    fallback = Setpoint(3, level_quaternion(tilted_yawed), (0.0, 0.0, 0.0), FAILSAFE_THRUST_FRACTION * 20.0)
    assert vehicle.failsafe_setpoint() == fallback, "no time: the thrust fraction"
    assert vehicle.failsafe_setpoint(1.0) == fallback, "no hover share, no velocity: the thrust fraction"
    vehicle.hover_share.update(15.0, 0.0)
    assert vehicle.failsafe_setpoint(1.0) == fallback, "a hover share without a velocity: the thrust fraction"
    vehicle.estimate(0.2, 1.0, height_z_m=-2.0)
    vehicle.descent.start(0.5)
    reference = FailsafeDescent(config.descent)
    reference.start(0.5)
    for now in (1.0, 1.05):  # the height profile starts at the first call's height
        expected = reference.thrust_n(15.0, 0.2, now, config.max_thrust_n, -2.0)
        got = vehicle.failsafe_setpoint(now)
        assert got == Setpoint(3, level_quaternion(tilted_yawed), (0.0, 0.0, 0.0), expected)
        assert got.thrust_n != fallback.thrust_n
    stale = 1.0 + config.vertical_velocity_max_age_s + 0.01
    assert vehicle.failsafe_setpoint(stale) == fallback, "an old velocity estimate: the thrust fraction"


# --------------------------------------------------------------------------- frames handed in directly
def tilted() -> tuple[float, float, float, float]:
    """A unit attitude with roll, pitch and yaw."""
    q = (0.8, 0.1, -0.1, 0.58)
    norm = sum(c * c for c in q) ** 0.5
    return tuple(c / norm for c in q)


def msg(frame: tuple[int, bytes], timestamp_s: float = 0.0, **flags: bool) -> can.Message:
    """A python-can message of one encoded frame (classic 11-bit id unless ``is_extended_id`` is given)."""
    flags.setdefault("is_extended_id", False)
    return can.Message(arbitration_id=frame[0], data=frame[1], timestamp=timestamp_s, **flags)


class Feeder:
    """Encodes downlink frames for one vehicle endpoint, each stream with its own rolling counter."""

    def __init__(self, vehicle: VehicleEndpoint) -> None:
        self.vehicle, self.codec, self.counters = vehicle, default_codec(), {}

    def _counter(self, key: tuple) -> int:
        counter = self.counters.get(key, 0)
        self.counters[key] = (counter + 1) % 16
        return counter

    def tick(self, tick: int, now_s: float, setpoint=None) -> list[Reason]:
        """TICK ``tick`` and (unless ``setpoint`` is False) both parts of ``setpoint``, all at ``now_s``."""
        from mavts_swarmlink.frames import Setpoint, encode_setpoint, encode_tick
        frames = [encode_tick(self.codec, tick)]
        if setpoint is not False:
            setpoint = setpoint or Setpoint(self.vehicle.vehicle_id, (1.0, 0.0, 0.0, 0.0), (0.1, 0.2, 0.3), 12.0)
            frames += encode_setpoint(self.codec, setpoint, tick)
        return [self.vehicle.handle(msg(f), now_s) for f in frames]

    def command(self, arm: bool, flight_mode: int, now_s: float, target: int | None = None) -> Reason:
        from mavts_swarmlink.frames import Command, encode_command
        target = self.vehicle.vehicle_id if target is None else target
        frame = encode_command(self.codec, Command(target, arm, flight_mode), self._counter(("command", target)))
        return self.vehicle.handle(msg(frame), now_s)

    def estop(self, code: int, now_s: float) -> Reason:
        from mavts_swarmlink.frames import EStop, encode_estop
        frame = encode_estop(self.codec, EStop(self.vehicle.vehicle_id, code), self._counter(("estop",)))
        return self.vehicle.handle(msg(frame), now_s)


def test_a_receive_stamp_exactly_the_age_limit_old_is_trusted(monkeypatch: pytest.MonkeyPatch) -> None:
    """Wall clock 1000.5 s at monotonic 10 s: a stamp of 999.5 s is monotonic 9 s, 1.0 s = the limit before
    now = 10 s, still trusted; 1 s + 2^-20 s old is not (now is used)."""
    from types import SimpleNamespace

    from mavts_swarmlink import endpoint_base
    from mavts_swarmlink.endpoint_base import MAX_RX_TIMESTAMP_AGE_S, receive_time_s
    assert MAX_RX_TIMESTAMP_AGE_S == 1.0
    monkeypatch.setattr(endpoint_base, "time", SimpleNamespace(time=lambda: 1000.5, monotonic=lambda: 10.0))
    assert receive_time_s(can.Message(arbitration_id=0x80, timestamp=999.5), 10.0) == 9.0
    assert receive_time_s(can.Message(arbitration_id=0x80, timestamp=999.5 - 2.0 ** -20), 10.0) == 10.0
    assert receive_time_s(can.Message(arbitration_id=0x80, timestamp=1000.75), 10.0) == 10.0  # future: now


def test_receive_all_judges_frames_at_now_unless_told_otherwise(frozen_clocks: tuple[float, float]) -> None:
    """``receive_all`` without ``rx_timestamps``: a heartbeat stamped 0.25 s ago counts at now."""
    wall, now = frozen_clocks
    bus = QueueBus([heartbeat(0, wall - 0.25)])
    try:
        vehicle = VehicleEndpoint(VehicleConfig(1), bus=bus)
        assert vehicle.receive_all(now, 10) == 1
        assert vehicle.load_heartbeat_time_s == now
    finally:
        bus.shutdown()


def test_the_no_bus_message_is_exactly_the_documented_one() -> None:
    with pytest.raises(RuntimeError) as error:
        LoadLink().receive_all(0.0, 1)
    assert str(error.value) == "this endpoint has no bus: call handle() with each received frame"


def test_after_poll_delivered_setpoints_and_vehicle_heartbeats_are_applied_not_collected() -> None:
    """Outside ``poll`` a delivered setpoint (vehicle) and a vehicle heartbeat (load) are applied and
    nothing is collected; ``poll`` then returns only what it handled itself."""
    from mavts_swarmlink.frames import Setpoint
    bus = QueueBus([])
    try:
        vehicle = VehicleEndpoint(VehicleConfig(1), bus=bus)
        link = LoadLink(LinkConfig(vehicle_ids=(1,)), bus=bus)
        assert vehicle.poll(1.0) == [] and link.poll(1.0) == []
        assert Feeder(vehicle).tick(5, 1.0) == [Reason.DECODED] * 3
        assert vehicle.setpoints_delivered == 1 and vehicle.last_setpoint_tick == 5
        own = Heartbeat(1, Health.NOMINAL, NodeMode.DISARMED, 3)
        assert link.handle(msg(encode_heartbeat(default_codec(), own, 0)), 1.0) == Reason.DECODED
        assert link.vehicles[1].heartbeat == own
        assert vehicle.poll(1.01) == [] and link.poll(1.01) == []
        bus.messages = [msg(f, 0.0) for f in setpoint_frames(6, Setpoint(1, (1.0, 0, 0, 0), (0, 0, 0), 8.0))]
        delivered = vehicle.poll(1.02)
        assert len(delivered) == 1 and delivered[0] is vehicle.last_setpoint and delivered[0].thrust_n == 8.0
    finally:
        bus.shutdown()


def setpoint_frames(tick: int, setpoint) -> list[tuple[int, bytes]]:
    from mavts_swarmlink.frames import encode_setpoint, encode_tick
    return [encode_tick(default_codec(), tick), *encode_setpoint(default_codec(), setpoint, tick)]


# --------------------------------------------------------------------------- load link


def test_the_link_applies_and_counts_vehicle_heartbeats_per_stream() -> None:
    """Vehicle 2's heartbeats: the decoded ones are applied whole (node, health, mode, uptime), mark it
    online at once, set last-seen and are counted; a repeated counter is a duplicate, never applied."""
    link = LoadLink(LinkConfig(vehicle_ids=(1, 2)))
    codec = default_codec()
    beat = Heartbeat(2, Health.ADVISORY, NodeMode.FAILSAFE, 1234)
    assert link.handle(msg(encode_heartbeat(codec, beat, 0)), 1.0) == Reason.DECODED
    health = link.vehicles[2]
    assert health.heartbeat == beat and health.last_heartbeat_s == 1.0 and health.online
    assert health.last_seen_s == 1.0 and health.heartbeat_count == 1
    again = Heartbeat(2, Health.WARNING, NodeMode.ESTOPPED, 1235)
    assert link.handle(msg(encode_heartbeat(codec, again, 0)), 1.01) == Reason.DUPLICATE
    assert health.heartbeat == beat and health.last_heartbeat_s == 1.0 and health.last_seen_s == 1.0
    assert health.heartbeat_count == 1
    for counter, now in ((1, 1.1), (2, 1.2)):
        assert link.handle(msg(encode_heartbeat(codec, again, counter)), now) == Reason.DECODED
    assert health.heartbeat == again and health.heartbeat_count == 3 and health.last_seen_s == 1.2
    assert (link.counters[Reason.DECODED.value], link.counters[Reason.DUPLICATE.value]) == (3, 1)
    assert (health.counters[Reason.DECODED.value], health.counters[Reason.DUPLICATE.value]) == (3, 1)
    assert link.vehicles[1].heartbeat_count == 0 and not link.vehicles[1].online


def _telemetry(vehicle_id: int, thrust_n: float = 30.0, tick: int = 4242):
    from mavts_swarmlink.frames import Telemetry
    from mavts_swarmlink.protocol import FlightMode, StatusFlag
    status = StatusFlag.ARMED | StatusFlag.SETPOINT_STALE | StatusFlag.ESTOPPED
    return Telemetry(vehicle_id, tilted(), (0.1, 0.2, 0.3), thrust_n, status, FlightMode.HOLD, 1.5,
                     tick)


def test_the_link_delivers_telemetry_samples_whole_with_every_field() -> None:
    """A heartbeat and three telemetry samples of vehicle 3 through ``poll``: returned in order, each
    telemetry field equal to what was sent (to its LSB)."""
    from mavts_swarmlink.frames import encode_telemetry
    codec = default_codec()
    sent = [_telemetry(3, 30.0 - k, 4242 + k) for k in range(3)]
    frames = [f for k, t in enumerate(sent) for f in encode_telemetry(codec, t, 5 + k, max_thrust_n=40.0)]
    beat = Heartbeat(3, Health.NOMINAL, NodeMode.ARMED, 77)
    bus = QueueBus([msg(encode_heartbeat(codec, beat, 0))] + [msg(f) for f in frames])
    try:
        link = LoadLink(LinkConfig(vehicle_ids=(3,)), bus=bus)
        got = link.poll(2.0)
    finally:
        bus.shutdown()
    assert len(got) == 4 and got[0] == beat and got[-1] is link.vehicles[3].telemetry
    for expected, telemetry in zip(sent, got[1:]):
        assert telemetry.vehicle_id == 3
        assert telemetry.quaternion_wxyz == pytest.approx(expected.quaternion_wxyz, abs=3e-4)
        assert len(telemetry.body_rate_rad_s) == 3
        assert telemetry.body_rate_rad_s == pytest.approx(expected.body_rate_rad_s, abs=0.002 + 1e-12)
        assert telemetry.thrust_n == pytest.approx(expected.thrust_n, abs=0.0025 + 1e-12)
        assert telemetry.status == expected.status and telemetry.flight_mode == expected.flight_mode
        assert telemetry.b_a_hat == pytest.approx(1.5, abs=5e-4) and telemetry.setpoint_tick == expected.setpoint_tick
    assert link.vehicles[3].telemetry_count == 3 and link.vehicles[3].telemetry_time_s == 2.0


def test_the_link_counts_each_abandoned_telemetry_sample_once() -> None:
    """Sample 0 (TM_ATT only) and sample 1 (TM_ATT, TM_RATE) are replaced unfinished: 2 incomplete, on the
    link and on the vehicle; the whole sample 2 is delivered."""
    from mavts_swarmlink.frames import encode_telemetry
    codec = default_codec()
    link = LoadLink(LinkConfig(vehicle_ids=(1,)))
    samples = [encode_telemetry(codec, _telemetry(1), k) for k in range(3)]
    now = 1.0
    for frame in [samples[0][0], *samples[1][:2], *samples[2]]:
        now += 0.001
        assert link.handle(msg(frame), now) == Reason.DECODED
    assert link.counters[Reason.INCOMPLETE.value] == 2
    assert link.vehicles[1].counters[Reason.INCOMPLETE.value] == 2
    assert link.vehicles[1].telemetry_count == 1


def test_a_telemetry_part_repeated_after_a_newer_sample_began_is_a_duplicate_on_its_stream() -> None:
    """TM_ATT #5, TM_RATE #6, then TM_ATT #5 again: its stream accepted #5 already (duplicate, section 4)."""
    from mavts_swarmlink.frames import encode_telemetry
    codec = default_codec()
    link = LoadLink(LinkConfig(vehicle_ids=(1,)))
    five, six = encode_telemetry(codec, _telemetry(1), 5), encode_telemetry(codec, _telemetry(1), 6)
    assert link.handle(msg(five[0]), 1.0) == Reason.DECODED
    assert link.handle(msg(six[1]), 1.001) == Reason.DECODED
    assert link.handle(msg(five[0]), 1.002) == Reason.DUPLICATE
    assert link.handle(msg(six[0]), 1.003) == Reason.DECODED
    assert link.handle(msg(six[0]), 1.004) == Reason.DUPLICATE


def test_telemetry_thrust_above_the_links_t_m_is_out_of_range() -> None:
    """36 N (inside the 40 N full scale) against the link's T_m = 32.99 N: out of range, not applied."""
    from mavts_swarmlink.frames import encode_telemetry
    link = LoadLink(LinkConfig(vehicle_ids=(1,)))
    frames = encode_telemetry(default_codec(), _telemetry(1, thrust_n=36.0), 0, max_thrust_n=40.0)
    assert [link.handle(msg(f), 1.0) for f in frames] == [Reason.DECODED, Reason.OUT_OF_RANGE, Reason.DECODED]
    assert link.vehicles[1].telemetry is None and link.vehicles[1].counters[Reason.OUT_OF_RANGE.value] == 1


def test_the_link_refuses_extended_remote_and_error_frames_carrying_a_heartbeat() -> None:
    """A valid heartbeat of vehicle 2 as an extended-id, a remote or an error frame: unknown id, not applied;
    the extended one is not in the id plan, so it is not counted against vehicle 2."""
    link = LoadLink(LinkConfig(vehicle_ids=(1, 2)))
    frame = encode_heartbeat(default_codec(), Heartbeat(2, Health.NOMINAL, NodeMode.ARMED, 9), 0)
    assert link.handle(msg(frame, is_extended_id=True), 1.0) == Reason.UNKNOWN_ID
    assert link.vehicles[2].counters[Reason.UNKNOWN_ID.value] == 0
    assert link.handle(msg(frame, is_remote_frame=True), 1.0) == Reason.UNKNOWN_ID
    assert link.handle(msg(frame, is_error_frame=True), 1.0) == Reason.UNKNOWN_ID
    assert link.counters[Reason.UNKNOWN_ID.value] == 3 and link.counters[Reason.DECODED.value] == 0
    health = link.vehicles[2]
    assert health.heartbeat is None and health.last_seen_s is None and not health.online

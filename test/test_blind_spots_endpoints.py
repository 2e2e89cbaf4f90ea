"""The endpoints' receive loop where the rig tests do not look: the frame limit and count, the clock a
frame is judged by, repeated receive errors, and the state ``poll`` leaves behind."""
from __future__ import annotations

import itertools
import time

import can
import pytest
from mavts_swarmlink.codec import default_codec
from mavts_swarmlink.frames import Heartbeat, encode_heartbeat
from mavts_swarmlink.load_link import LoadLink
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


@pytest.mark.parametrize("rx_timestamps", [False, True])
def test_a_frame_is_judged_at_now_unless_its_receive_time_is_asked_for(rx_timestamps: bool) -> None:
    """A heartbeat received 0.3 s before the poll: at its receive time with ``rx_timestamps``, else at now."""
    now = time.monotonic()
    bus = QueueBus([heartbeat(0, time.time() - 0.3)])
    try:
        vehicle = VehicleEndpoint(VehicleConfig(1), bus=bus)
        assert vehicle.poll(now, rx_timestamps=rx_timestamps) == []
        expected = now - 0.3 if rx_timestamps else now
        assert vehicle.load_heartbeat_time_s == pytest.approx(expected, abs=0.05)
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

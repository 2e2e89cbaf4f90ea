"""Swarmlink endpoints over python-can virtual buses: failsafe, offline, commands, bad input."""
from __future__ import annotations

import itertools
from contextlib import ExitStack
from pathlib import Path

import can
import pytest
from mavts_swarmlink.bus import BusConfig, ReopeningBus, open_bus, open_reopening_bus, socketcan_available
from mavts_swarmlink.endpoint_base import receive_time_s
from mavts_swarmlink.frames import Setpoint
from mavts_swarmlink.load_link import LinkConfig, LoadLink
from mavts_swarmlink.protocol import (DEFAULT_MAX_THRUST_N, OFFLINE_TIMEOUT_S, RECOVERY_TICKS, SETPOINT_TIMEOUT_S,
                                      FlightMode, Health, NodeMode, StatusFlag)
from mavts_swarmlink.reasons import Reason
from mavts_swarmlink.vehicle_endpoint import VehicleConfig, VehicleEndpoint, VehicleReport, level_quaternion

DT = 0.01
REPORT = VehicleReport((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 10.0, b_a_hat=0.25)
_channels = itertools.count()


def setpoints(ids: tuple[int, ...], thrust: float = 12.0) -> list[Setpoint]:
    yaw = level_quaternion((0.8, 0.1, -0.1, 0.58))
    return [Setpoint(v, yaw, (0.0, 0.0, 0.1 * v), thrust) for v in ids]


class Rig:
    """A load link and vehicle endpoints, each on its own virtual bus of one channel."""

    def __init__(self, stack: ExitStack, ids: tuple[int, ...] = (1, 2, 3), interface: str = "virtual",
                 channel: str | None = None) -> None:
        channel = channel or f"swarmlink-test-{next(_channels)}"
        config = BusConfig(interface=interface, channel=channel)
        self.ids = ids
        self.link = LoadLink(LinkConfig(vehicle_ids=ids), bus=stack.enter_context(open_bus(config)))
        self.vehicles = {v: VehicleEndpoint(VehicleConfig(v), bus=stack.enter_context(open_bus(config)))
                         for v in ids}
        self.now = 0.0
        self.silent: set[int] = set()   # vehicles that send nothing
        self.deaf: set[int] = set()     # vehicles that receive nothing (their frames are dropped)

    def step(self, send: bool = True, thrust: float = 12.0) -> None:
        self.now = round(self.now + DT, 9)
        if send:
            self.link.send_tick(setpoints(self.ids, thrust), self.now)
        self.link.send_due(self.now)
        for vehicle_id, vehicle in self.vehicles.items():
            if vehicle_id in self.deaf:
                while vehicle.bus.recv(timeout=0.0) is not None:
                    pass
            else:
                vehicle.poll(self.now)
            if vehicle_id not in self.silent:
                vehicle.send_due(self.now, REPORT)
        self.link.poll(self.now)

    def run(self, steps: int, **kwargs: object) -> None:
        for _ in range(steps):
            self.step(**kwargs)


@pytest.fixture
def rig():
    with ExitStack() as stack:
        yield Rig(stack)


def test_setpoints_reach_every_vehicle_and_telemetry_comes_back(rig: Rig) -> None:
    rig.run(20)
    for vehicle_id, vehicle in rig.vehicles.items():
        sent = setpoints(rig.ids)[vehicle_id - 1]
        got = vehicle.last_setpoint
        assert got.vehicle_id == vehicle_id
        assert max(abs(a - b) for a, b in zip(got.quaternion_wxyz, sent.quaternion_wxyz)) < 2.5e-4
        assert max(abs(a - b) for a, b in zip(got.body_rate_rad_s, sent.body_rate_rad_s)) <= 0.002 + 1e-12
        assert abs(got.thrust_n - sent.thrust_n) <= 0.0025 + 1e-12
        assert vehicle.last_setpoint_tick == rig.link.next_tick - 1
        assert vehicle.counters[Reason.DECODED.value] >= 3 * 20
        assert sum(vehicle.counters[r.value] for r in Reason if r not in (Reason.DECODED, Reason.IGNORED)) == 0
        health = rig.link.vehicles[vehicle_id]
        assert health.online and health.heartbeat.mode == NodeMode.DISARMED
        assert health.telemetry is not None and abs(health.telemetry.b_a_hat - 0.25) < 1e-3
        assert health.telemetry.status & StatusFlag.ARMED == 0
    assert rig.link.counters[Reason.DECODED.value] > 0


def test_arm_then_failsafe_within_timeout_and_recovery_after_n_ticks(rig: Rig) -> None:
    rig.run(RECOVERY_TICKS + 2)
    rig.link.send_command(True, FlightMode.FLIGHT, rig.now)
    rig.run(5)  # one telemetry period (25 Hz)
    vehicle = rig.vehicles[2]
    assert vehicle.mode == NodeMode.ARMED and vehicle.flight_mode == FlightMode.FLIGHT
    assert rig.link.vehicles[2].telemetry.flight_mode == FlightMode.FLIGHT
    last_valid = vehicle.last_valid_time_s
    rig.run(3, send=False)  # the load computer stops sending setpoints
    # Failsafe exactly when the timeout expires, whatever the polling.
    assert vehicle.output(last_valid + SETPOINT_TIMEOUT_S - 1e-9).mode == NodeMode.ARMED
    fallback = vehicle.output(last_valid + SETPOINT_TIMEOUT_S + 1e-6)
    assert fallback.mode == NodeMode.FAILSAFE and fallback.tick is None
    assert fallback.setpoint.body_rate_rad_s == (0.0, 0.0, 0.0)
    assert abs(fallback.setpoint.thrust_n - 0.9 * vehicle.last_setpoint.thrust_n) < 1e-9
    assert fallback.setpoint.quaternion_wxyz[1:3] == (0.0, 0.0)  # level, yaw kept
    rig.run(12, send=False)  # more than one heartbeat period: the load computer sees it
    assert rig.link.vehicles[2].heartbeat.mode == NodeMode.FAILSAFE
    assert rig.link.vehicles[2].heartbeat.health == Health.CAUTION
    assert rig.link.vehicles[2].telemetry.status & StatusFlag.FAILSAFE
    # Recovery: only after RECOVERY_TICKS consecutive valid ticks.
    for index in range(1, RECOVERY_TICKS + 1):
        rig.step()
        expected = NodeMode.ARMED if index >= RECOVERY_TICKS else NodeMode.FAILSAFE
        assert vehicle.output(rig.now).mode == expected, index
    assert vehicle.output(rig.now).tick == rig.link.next_tick - 1


def test_a_missing_tick_restarts_the_recovery_count(rig: Rig) -> None:
    rig.run(RECOVERY_TICKS + 1)
    rig.link.send_command(True, FlightMode.FLIGHT, rig.now)
    rig.run(1)
    rig.run(6, send=False)
    vehicle = rig.vehicles[1]
    assert vehicle.output(rig.now).mode == NodeMode.FAILSAFE
    rig.deaf.add(1)
    rig.run(RECOVERY_TICKS - 1)  # other vehicles recover ...
    assert rig.vehicles[3].output(rig.now).mode == NodeMode.FAILSAFE
    rig.run(1)
    assert rig.vehicles[3].output(rig.now).mode == NodeMode.ARMED
    rig.deaf.clear()
    rig.run(1)  # ... vehicle 1 now has only one tick after a gap
    rig.deaf.add(1)
    rig.run(1)  # one tick lost: the streak restarts
    rig.deaf.clear()
    rig.run(RECOVERY_TICKS - 1)
    assert vehicle.output(rig.now).mode == NodeMode.FAILSAFE
    rig.run(1)
    assert vehicle.output(rig.now).mode == NodeMode.ARMED


def test_silent_vehicle_goes_offline_in_time_and_others_stay_online(rig: Rig) -> None:
    rig.run(30)
    assert rig.link.online(rig.now) == {1: True, 2: True, 3: True}
    rig.silent.add(2)
    last = rig.link.vehicles[2].last_heartbeat_s
    while rig.now < last + OFFLINE_TIMEOUT_S - 1e-9:
        rig.step()
        assert rig.link.vehicles[2].online, rig.now
    rig.step()
    assert rig.now <= last + OFFLINE_TIMEOUT_S + DT
    assert rig.link.online(rig.now) == {1: True, 2: False, 3: True}
    # Exactly three heartbeat periods: online at the bound, offline just after.
    probe = LoadLink(LinkConfig(vehicle_ids=(2,)))
    probe.vehicles[2].last_heartbeat_s = 1.0
    assert probe.update(1.0 + OFFLINE_TIMEOUT_S) == [(2, True)]
    assert probe.update(1.0 + OFFLINE_TIMEOUT_S + 1e-6) == [(2, False)]
    rig.silent.clear()
    rig.run(12)
    assert rig.link.online(rig.now) == {1: True, 2: True, 3: True}


def test_emergency_stop_latches_until_disarm(rig: Rig) -> None:
    rig.run(RECOVERY_TICKS + 1)
    rig.link.send_command(True, FlightMode.FLIGHT, rig.now)
    rig.run(1)
    assert all(v.mode == NodeMode.ARMED for v in rig.vehicles.values())
    assert rig.link.send_estop(rig.now, target=3) == 3
    rig.run(1)
    assert rig.vehicles[3].output(rig.now).setpoint is None
    assert rig.vehicles[3].mode == NodeMode.ESTOPPED and rig.vehicles[1].mode == NodeMode.ARMED
    assert rig.vehicles[3].health(rig.now) == Health.WARNING
    rig.link.send_command(True, FlightMode.FLIGHT, rig.now)  # arming does not clear it
    rig.run(5)
    assert rig.vehicles[3].mode == NodeMode.ESTOPPED
    assert rig.link.vehicles[3].telemetry.status & StatusFlag.ESTOPPED
    rig.link.send_command(False, FlightMode.IDLE, rig.now, target=3)
    rig.run(1)
    assert rig.vehicles[3].mode == NodeMode.DISARMED and rig.vehicles[2].mode == NodeMode.ARMED
    rig.link.send_estop(rig.now)
    rig.run(1)
    assert all(v.mode == NodeMode.ESTOPPED for v in rig.vehicles.values())


def test_rejected_tick_puts_nothing_on_the_bus(rig: Rig) -> None:
    rig.run(2)
    tick = rig.link.next_tick
    sent = rig.link.tx_frames
    bad = setpoints(rig.ids)
    bad[1] = Setpoint(2, bad[1].quaternion_wxyz, bad[1].body_rate_rad_s, DEFAULT_MAX_THRUST_N + 1.0)
    for broken, signal in ((bad, "vehicle 2.*THRUST"),
                           ([*setpoints(rig.ids)[:2], Setpoint(3, (1, 0, 0, float("nan")), (0, 0, 0), 1.0)],
                            "vehicle 3.*quaternion"),
                           ([*setpoints(rig.ids), setpoints((1,))[0]], "twice"),
                           ([Setpoint(15, (1, 0, 0, 0), (0, 0, 0), 1.0)], "vehicle_id")):
        with pytest.raises(ValueError, match=signal):
            rig.link.send_tick(broken, rig.now)
    assert rig.link.next_tick == tick and rig.link.tx_frames == sent
    for vehicle in rig.vehicles.values():
        assert vehicle.bus.recv(timeout=0.0) is None


def test_receive_time_from_the_frame_timestamp() -> None:
    import time
    now = time.monotonic()
    stamped = can.Message(arbitration_id=0x02F, data=bytes(4), timestamp=time.time() - 0.2)
    assert receive_time_s(stamped, now) == pytest.approx(now - 0.2, abs=0.05)
    assert receive_time_s(can.Message(arbitration_id=0x02F, timestamp=0.0), now) == now
    assert receive_time_s(can.Message(arbitration_id=0x02F, timestamp=time.time() + 5.0), now) == now
    assert receive_time_s(can.Message(arbitration_id=0x02F, timestamp=time.time() - 50.0), now) == now


def test_periodic_frames_keep_their_grid_and_never_burst() -> None:
    with can.Bus(interface="virtual", channel="swarmlink-grid") as bus, \
            can.Bus(interface="virtual", channel="swarmlink-grid") as listener:
        vehicle = VehicleEndpoint(VehicleConfig(1), bus=bus)
        times = [0.0, 0.05, 0.1, 0.199, 0.2, 0.21, 5.0, 5.001, 5.05, 5.1]
        sent = [vehicle.send_due(t, REPORT) for t in times]
        # Heartbeat (1 frame) due at 0, 0.1, 0.2, then 5.0 and 5.1: the stall sends one, not 48.
        # Telemetry (3 frames) due every 40 ms: 0, 0.04 (sent 0.05), 0.08 (0.1), 0.12 (0.199), then the
        # grid restarts at 0.239 instead of catching up; after the stall 5.0, 5.04 (5.05), 5.08 (5.1).
        assert sent == [4, 3, 4, 3, 1, 0, 4, 0, 3, 4]
        assert vehicle.heartbeats_sent == 5 and vehicle.telemetry_sent == 7
        assert sum(1 for _ in iter(lambda: listener.recv(timeout=0.0), None)) == sum(sent)


def test_send_errors_are_counted_not_raised() -> None:
    class FullBus(can.BusABC):
        def __init__(self) -> None:
            super().__init__(channel="full")

        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            raise can.CanOperationError("transmit buffer full")

        def _recv_internal(self, timeout: float | None):
            return None, False

    bus = FullBus()
    try:
        link = LoadLink(bus=bus)
        link.send_tick(setpoints((1, 2)), 0.0)
        assert link.tx_errors == 5 and link.tx_frames == 0
    finally:
        bus.shutdown()


class BrokenBus(can.BusABC):
    """A bus whose every receive raises, as SocketCAN's does when its device goes away."""

    def __init__(self) -> None:
        super().__init__(channel="broken")
        self.receives = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise can.CanOperationError("Failed to transmit: No such device", 19)

    def _recv_internal(self, timeout: float | None):
        self.receives += 1
        raise can.CanOperationError("Failed to receive: No such device", 19)


def test_a_receive_error_is_counted_and_never_escapes() -> None:
    bus = BrokenBus()
    try:
        link = LoadLink(bus=bus)
        assert link.poll(0.0) == [] and link.rx_errors == 1 and bus.receives == 1
        vehicle = VehicleEndpoint(VehicleConfig(1), bus=bus)
        assert vehicle.poll(0.0) == [] and vehicle.rx_errors == 1
        assert vehicle.send_due(0.0, REPORT) == 0 and vehicle.tx_errors == 4  # heartbeat + 3 telemetry frames
    finally:
        bus.shutdown()


def test_a_bus_that_went_away_is_reopened_with_a_bounded_back_off() -> None:
    clock = {"now": 0.0}
    opened: list[float] = []
    refuse_until = {"s": 0.0}
    changes: list[bool] = []

    def opener() -> can.BusABC:
        opened.append(clock["now"])
        if clock["now"] < refuse_until["s"]:
            raise OSError(19, "No such device")
        return BrokenBus() if len(opened) == 1 else can.Bus(interface="virtual", channel="swarmlink-reopen")

    bus = ReopeningBus(opener, lambda: clock["now"], lambda up, why: changes.append(up))
    refuse_until["s"] = 2.0
    try:
        assert bus.up and bus.recv(timeout=0.0) is None  # the receive raises: the bus is gone
        assert not bus.up and changes == [False] and bus.failures == 1
        with pytest.raises(can.CanOperationError, match="bus is down"):
            bus.send(can.Message(arbitration_id=0x02F, data=bytes(4)))
        for step in range(300):  # poll at 100 Hz for 3 s
            clock["now"] = round(0.01 * step, 9)
            bus.recv(timeout=0.0)
        # Retries after 0.1 s, then 0.2, 0.4, 0.8, then every 1 s: the first at or after 2.0 s opens.
        assert opened == pytest.approx([0.0, 0.1, 0.3, 0.7, 1.5, 2.5])
        assert bus.up and bus.reopens == 1 and changes == [False, True] and bus.failures == 5
        assert "No such device" in bus.last_error
    finally:
        bus.shutdown()


def test_a_reopening_bus_logs_across_reopens(tmp_path: Path) -> None:
    log = tmp_path / "capture.log"
    bus, reopening = open_reopening_bus(BusConfig(channel="swarmlink-reopen-log", log_path=str(log)))
    with open_bus(BusConfig(channel="swarmlink-reopen-log")) as peer:
        LoadLink(bus=bus).send_tick(setpoints((1,)), 0.0)
        assert peer.recv(timeout=1.0) is not None and reopening.up
    bus.shutdown()
    assert len(list(can.CanutilsLogReader(str(log)))) == 3


def test_open_bus_configuration(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="udp_multicast"):
        BusConfig(interface="udp_multicast")
    with pytest.raises(ValueError, match="not a python-can interface"):
        BusConfig(interface="no_such_bus")
    if not socketcan_available("vcan_missing0"):
        with pytest.raises(OSError, match="vcan_missing0"):
            open_bus(BusConfig(interface="socketcan", channel="vcan_missing0"))
    log = tmp_path / "capture.asc"
    with open_bus(BusConfig(channel="swarmlink-log", log_path=str(log))) as sender, \
            open_bus(BusConfig(channel="swarmlink-log")) as receiver:
        LoadLink(bus=sender).send_tick(setpoints((1,)), 0.0)
        assert receiver.recv(timeout=1.0) is not None
    assert len(list(can.ASCReader(str(log)))) == 3
    # candump: the frames we send are labelled with our channel, not python-can's default "vcan0".
    candump = tmp_path / "capture.log"
    with open_bus(BusConfig(channel="swarmlink-candump", log_path=str(candump))) as sender, \
            open_bus(BusConfig(channel="swarmlink-candump")) as receiver:
        LoadLink(bus=sender).send_tick(setpoints((1,)), 0.0)
        assert receiver.recv(timeout=1.0) is not None
    logged = list(can.CanutilsLogReader(str(candump)))
    assert len(logged) == 3 and {m.channel for m in logged} == {"swarmlink-candump"}
    assert not any(m.is_rx for m in logged)


def test_link_over_vcan0(vcan0: str) -> None:
    with ExitStack() as stack:
        rig = Rig(stack, interface="socketcan", channel=vcan0)
        for _ in range(30):
            rig.step()
        assert all(v.last_setpoint_tick == rig.link.next_tick - 1 for v in rig.vehicles.values())
        assert rig.link.online(rig.now) == {1: True, 2: True, 3: True}

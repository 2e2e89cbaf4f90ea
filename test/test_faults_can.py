"""The CAN rows of the fault table: each row run on the offline rig, and the injector itself."""
from __future__ import annotations

import errno
import json
import random
from dataclasses import replace
from pathlib import Path

import can
import pytest
from mavts_bringup.faults import can_faults
from mavts_bringup.faults.can_bus import CanFault, FaultKind, Injector
from mavts_bringup.faults.can_rig import CanRig, tick_setpoints
from mavts_bringup.faults.cli import run_case
from mavts_bringup.faults.table import select
from mavts_swarmlink.protocol import NodeMode
from mavts_swarmlink.reasons import Reason

CLOCK = {"now": 0.0}


def _clock() -> float:
    return CLOCK["now"]


@pytest.mark.parametrize("name", list(can_faults.SCENARIOS))
def test_can_row(name: str, tmp_path: Path) -> None:
    scenario = can_faults.SCENARIOS[name][4]
    result = run_case(select([name])[0], tmp_path, seed=0)
    record = json.loads((tmp_path / name / "can_row.json").read_text())
    assert result.passed, (result.detail, record["problems"])
    assert result.detection_time_s is not None and result.detection_time_s <= scenario.detection_bound_s + 1e-9
    assert record["recovery_s"] is not None and record["recovery_s"] <= scenario.recovery_bound_s + 1e-9
    assert record["applied_setpoints"] > 0 and not record["problems"]
    injected = sum(sum(counts.values()) for counts in record["injections"].values())
    assert injected > 0, record["injections"]


@pytest.mark.slow  # the 100 000-frame fuzz
def test_can_fuzz_row(tmp_path: Path) -> None:
    result = run_case(select(["can_fuzz"])[0], tmp_path, seed=0)
    text = (tmp_path / "can_fuzz" / "fuzz.txt").read_text()
    assert result.passed, result.detail
    assert int(text.split()[0]) >= 100_000 and "no violation" in text


def test_rows_hold_with_another_seed(tmp_path: Path) -> None:
    for name in ("can_drop_10_percent", "can_garbage_burst", "can_bus_gone"):
        result = run_case(select([name])[0], tmp_path, seed=7)
        assert result.passed, (name, result.detail)


def test_the_judge_flags_a_setpoint_that_was_not_sent_or_is_old() -> None:
    with CanRig({}, seed=0) as rig:
        rig.run_until(0.5)
        old_tick = rig.link.next_tick - 11  # sent 0.1 s ago: beyond the setpoint timeout
        setpoint = tick_setpoints(old_tick)[0]
        rig.check_applied(1, NodeMode.ARMED, setpoint, old_tick)
        wrong = tick_setpoints(rig.link.next_tick - 1)[0]
        rig.check_applied(1, NodeMode.ARMED, replace(wrong, thrust_n=wrong.thrust_n + 0.1), rig.link.next_tick - 1)
        rig.check_applied(2, NodeMode.DISARMED, setpoint, None)
    assert len(rig.violations) == 3, rig.violations
    assert "sent 0.100 s ago" in rig.violations[0] and "DISARMED applies" in rig.violations[2]


def _pair(faults: tuple[CanFault, ...], seed: int = 1):
    injector = Injector("probe", faults, _clock, seed)
    channel = f"faults-can-probe-{random.Random(seed).random()}"
    return injector, injector.open(channel), can.Bus(interface="virtual", channel=channel)


def _drain(bus: can.BusABC) -> list[can.Message]:
    return list(iter(lambda: bus.recv(timeout=0.0), None))


def test_the_injector_drops_flips_and_duplicates_what_it_says() -> None:
    CLOCK["now"] = 0.5
    faults = tuple(CanFault(kind, 0.0, 1.0, probability=0.3)
                   for kind in (FaultKind.DROP, FaultKind.BITFLIP, FaultKind.DUPLICATE))
    injector, faulty, peer = _pair(faults)
    try:
        sent = [can.Message(arbitration_id=0x100 + i, data=bytes([i, 0, 0, 0]), is_extended_id=False)
                for i in range(200)]
        for message in sent:
            peer.send(message)
        got = _drain(faulty)
        counts = injector.counts()
        assert len(got) == 200 - counts["dropped"] + counts["duplicated"] == injector.delivered
        assert 30 < counts["dropped"] < 90 and counts["flipped"] > 20 and counts["duplicated"] > 20
        changed = sum(1 for m in got if bytes(m.data) != bytes([m.arbitration_id - 0x100, 0, 0, 0]))
        assert changed >= counts["flipped"]  # a flipped frame's copy is flipped too
        CLOCK["now"] = 1.0  # the window is over: frames pass untouched
        peer.send(sent[0])
        assert [bytes(m.data) for m in _drain(faulty)] == [bytes(sent[0].data)]
    finally:
        faulty.shutdown()
        peer.shutdown()


def test_the_injector_stalls_the_queue_then_refuses_then_drains_in_order() -> None:
    CLOCK["now"] = 0.0
    injector, faulty, peer = _pair((CanFault(FaultKind.BUFFER_FULL, 0.0, 1.0, capacity=3),))
    try:
        for i in range(3):
            faulty.send(can.Message(arbitration_id=0x200 + i, data=b"\x00", is_extended_id=False))
        with pytest.raises(can.CanOperationError) as refused:
            faulty.send(can.Message(arbitration_id=0x210, data=b"\x00", is_extended_id=False))
        assert refused.value.error_code == errno.ENOBUFS and _drain(peer) == []
        CLOCK["now"] = 1.0
        faulty.recv(timeout=0.0)
        assert [m.arbitration_id for m in _drain(peer)] == [0x200, 0x201, 0x202]
    finally:
        faulty.shutdown()
        peer.shutdown()


def test_a_gone_bus_refuses_open_send_and_receive() -> None:
    CLOCK["now"] = 0.0
    injector, faulty, peer = _pair((CanFault(FaultKind.GONE, 0.5, 1.0),))
    try:
        CLOCK["now"] = 0.6
        with pytest.raises(can.CanOperationError):
            faulty.send(can.Message(arbitration_id=0x100, data=b"", is_extended_id=False))
        with pytest.raises(can.CanOperationError):
            faulty.recv(timeout=0.0)
        with pytest.raises(OSError, match="does not exist"):
            injector.open("elsewhere")
        assert injector.counts() == {"gone_transmit": 1, "gone_receive": 1, "gone_open": 1}
    finally:
        faulty.shutdown()
        peer.shutdown()


def test_garbage_arrives_at_its_rate_and_is_counted_by_reason() -> None:
    CLOCK["now"] = 0.0
    with CanRig({"vehicle1": (CanFault(FaultKind.GARBAGE, 0.0, 0.1, rate_hz=2000.0),)}, seed=3) as rig:
        rig.run_until(0.2)
        garbage = rig.injectors["vehicle1"].counts()["garbage"]
        vehicle = rig.vehicles[1]
        malformed = sum(vehicle.counters[r.value] for r in (Reason.UNKNOWN_ID, Reason.WRONG_LENGTH, Reason.CORRUPT,
                                                             Reason.OUT_OF_RANGE))
    assert garbage == 200 and malformed == garbage
    assert not rig.violations and not rig.unaccounted()


def test_a_fault_outside_its_bounds_is_refused() -> None:
    with pytest.raises(ValueError, match="probability"):
        CanFault(FaultKind.DROP, 0.0, 1.0, probability=1.5)
    with pytest.raises(ValueError, match="start_s"):
        CanFault(FaultKind.GONE, 1.0, 1.0)
    with pytest.raises(ValueError, match="unknown endpoints"):
        CanRig({"vehicle9": ()}, seed=0)


@pytest.mark.ros
@pytest.mark.slow  # swarmlink_hil through 1.5 s of bus faults and back
def test_the_nodes_survive_send_errors_and_a_vanished_bus(ros_env: dict[str, str], tmp_path: Path) -> None:
    """swarmlink_hil on the injector's python-can interface: SIGUSR1 starts send errors, then a 1 s outage."""
    import os
    import signal

    from mavts_controller.nodes.node_params import COMMAND_QOS, CONTROL_QOS, DIAGNOSTIC_QOS
    from ros_harness import client_node, installed_executable, logged_process, spin_until

    from mavts_msgs.msg import FlightMode, LinkHealthArray, LoadReference, VehicleSetpoint, VehicleSetpointArray

    env = dict(ros_env, MAVTS_CAN_FAULTS="send_error:0.5,gone:1.0")
    command = [installed_executable(env, "mavts_swarmlink", "swarmlink_hil"), "--ros-args", "-r", "__ns:=/f",
               "-p", "can_interface:=mavts_faulty", "-p", "can_channel:=test_faults_can", "-p", "health_rate_hz:=20.0"]
    log = tmp_path / "swarmlink_hil.log"
    with logged_process(command, env, log) as process, \
            client_node("faults_can_client", int(env["ROS_DOMAIN_ID"])) as (node, executor):
        commands: list[VehicleSetpointArray] = []
        health: list[LinkHealthArray] = []
        node.create_subscription(VehicleSetpointArray, "/f/plant/vehicle_commands", commands.append, CONTROL_QOS)
        node.create_subscription(LinkHealthArray, "/f/swarmlink/link_health", health.append, DIAGNOSTIC_QOS)
        setpoints = node.create_publisher(VehicleSetpointArray, "/f/controller/setpoints", CONTROL_QOS)
        reference = node.create_publisher(LoadReference, "/f/reference", COMMAND_QOS)
        reference.publish(LoadReference(mode=FlightMode(mode=FlightMode.FLIGHT)))
        tick = {"n": 0}

        def tracking() -> bool:
            assert process.poll() is None, log.read_text()[-3000:]
            message = VehicleSetpointArray(tick=tick["n"])
            for vehicle_id in (1, 2, 3):
                setpoint = VehicleSetpoint(vehicle_id=vehicle_id, thrust_n=10.0 + vehicle_id)
                setpoint.attitude.w = 1.0
                message.setpoints.append(setpoint)
            setpoints.publish(message)
            tick["n"] += 1
            last = commands[-1].setpoints if commands else []
            return (len(last) == 3 and [s.thrust_n for s in last] == pytest.approx([11.0, 12.0, 13.0], abs=1e-2)
                    and bool(health) and health[-1].bus.online and all(n.online for n in health[-1].nodes))

        def seen(condition) -> bool:
            tracking()
            return bool(health) and condition(health[-1])

        assert spin_until(executor, tracking, 30.0), log.read_text()[-3000:]
        os.killpg(process.pid, signal.SIGUSR1)  # send errors for 0.5 s
        assert spin_until(executor, lambda: seen(lambda h: h.bus.tx_errors > 0), 10.0)
        assert spin_until(executor, lambda: seen(lambda h: not all(n.online for n in h.nodes)), 10.0)
        assert spin_until(executor, tracking, 10.0), log.read_text()[-3000:]
        os.killpg(process.pid, signal.SIGUSR1)  # the bus is gone for 1 s
        assert spin_until(executor, lambda: seen(lambda h: not h.bus.online), 10.0)
        assert spin_until(executor, lambda: tracking() and health[-1].bus.bus_reopens >= 1, 15.0), \
            log.read_text()[-3000:]
        assert process.poll() is None
    text = log.read_text()
    assert "went away" in text and "is back" in text and "Traceback" not in text, text[-3000:]

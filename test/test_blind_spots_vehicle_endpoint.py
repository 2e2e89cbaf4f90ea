"""The vehicle endpoint where the rig tests do not look, with frames handed in directly at chosen times [s]:
the load heartbeat, commands, the arming decision, each time bound at equality (binary-exact
configurations), the streak, setpoint parts, the hover share, the re-engagement ramp and the failsafe
descent's inputs."""
from __future__ import annotations

import pytest
from mavts_swarmlink.codec import default_codec
from mavts_swarmlink.frames import Heartbeat, encode_heartbeat
from mavts_swarmlink.protocol import LOAD_NODE_ID, Health, NodeMode
from mavts_swarmlink.reasons import Reason
from mavts_swarmlink.vehicle_endpoint import VehicleConfig, VehicleEndpoint, VehicleOutput
from test_blind_spots_endpoints import Feeder, setpoint_frames, heartbeat, msg, tilted


# --------------------------------------------------------------------------- vehicle endpoint
def test_the_vehicle_applies_the_load_heartbeat_and_only_it() -> None:
    """The load's heartbeat is stored whole; a repeat is a duplicate; another vehicle's is ignored."""
    vehicle = VehicleEndpoint(VehicleConfig(1))
    codec = default_codec()
    load = Heartbeat(LOAD_NODE_ID, Health.ADVISORY, NodeMode.ARMED, 4321)
    assert vehicle.handle(msg(encode_heartbeat(codec, load, 3)), 1.0) == Reason.DECODED
    assert vehicle.load_heartbeat == load and vehicle.load_heartbeat_time_s == 1.0
    other = Heartbeat(LOAD_NODE_ID, Health.WARNING, NodeMode.ESTOPPED, 4322)
    assert vehicle.handle(msg(encode_heartbeat(codec, other, 3)), 1.01) == Reason.DUPLICATE
    peer = Heartbeat(2, Health.CAUTION, NodeMode.FAILSAFE, 5)
    assert vehicle.handle(msg(encode_heartbeat(codec, peer, 0)), 1.02) == Reason.IGNORED
    assert vehicle.load_heartbeat == load and vehicle.load_heartbeat_time_s == 1.0
    assert vehicle.handle(msg(encode_heartbeat(codec, other, 4)), 1.1) == Reason.DECODED
    assert vehicle.load_heartbeat == other


def test_the_load_is_online_up_to_and_at_its_offline_timeout() -> None:
    """load_offline_timeout_s = 0.25 s (exact in binary): online from the heartbeat at 1 s through 1.25 s."""
    vehicle = VehicleEndpoint(VehicleConfig(1, load_offline_timeout_s=0.25))
    assert not vehicle.load_online(5.0)
    assert vehicle.handle(heartbeat(0, 0.0), 1.0) == Reason.DECODED
    assert vehicle.load_online(1.0) and vehicle.load_online(1.25)
    assert not vehicle.load_online(1.25 + 2.0 ** -20)


def test_estop_keeps_its_code_and_output_reports_the_mode_without_a_setpoint() -> None:
    vehicle = VehicleEndpoint(VehicleConfig(1))
    assert vehicle.output(0.5) == VehicleOutput(NodeMode.DISARMED, None, None)
    assert Feeder(vehicle).estop(7, 1.0) == Reason.DECODED
    assert vehicle.estop_code == 7
    assert vehicle.output(1.0) == VehicleOutput(NodeMode.ESTOPPED, None, None)


def test_a_command_arms_by_its_arm_bit_not_by_its_flight_mode() -> None:
    """Arm with flight mode IDLE (0) arms (into FAILSAFE: no setpoints); disarm with FLIGHT (2) disarms."""
    from mavts_swarmlink.protocol import FlightMode
    vehicle = VehicleEndpoint(VehicleConfig(1))
    feeder = Feeder(vehicle)
    assert feeder.command(True, FlightMode.IDLE, 1.0) == Reason.DECODED
    assert vehicle.mode == NodeMode.FAILSAFE and vehicle.flight_mode == FlightMode.IDLE
    assert feeder.command(False, FlightMode.FLIGHT, 1.1) == Reason.DECODED
    assert vehicle.mode == NodeMode.DISARMED and vehicle.flight_mode == FlightMode.FLIGHT


def ticks(feeder: Feeder, first: int, count: int, start_s: float, step_s: float = 2.0 ** -7, setpoint=None) -> float:
    """``count`` whole valid ticks from ``first``, ``step_s`` apart from ``start_s``; the time of the last."""
    now = start_s
    for k in range(count):
        now = start_s + k * step_s
        assert feeder.tick(first + k, now, setpoint) == [Reason.DECODED] * 3
    return now


@pytest.mark.parametrize("valid_ticks, expected", [(2, NodeMode.FAILSAFE), (3, NodeMode.ARMED)])
def test_arming_goes_armed_only_with_a_fresh_streak_of_recovery_ticks(valid_ticks: int, expected: NodeMode) -> None:
    """recovery_ticks = 3: arming right after 2 consecutive valid ticks gives FAILSAFE, after exactly 3 ARMED
    (section 5, DISARMED --COMMAND arm-->), decided when the command arrives."""
    vehicle = VehicleEndpoint(VehicleConfig(1, recovery_ticks=3))
    feeder = Feeder(vehicle)
    now = ticks(feeder, 40, valid_ticks, 1.0)
    assert vehicle.valid_streak == valid_ticks
    assert feeder.command(True, 2, now) == Reason.DECODED
    assert vehicle.mode == expected


def test_arming_after_the_streak_went_stale_gives_failsafe() -> None:
    """Three valid ticks, then the command 1 s later (setpoints no longer fresh): FAILSAFE at once."""
    vehicle = VehicleEndpoint(VehicleConfig(1, recovery_ticks=3))
    feeder = Feeder(vehicle)
    now = ticks(feeder, 40, 3, 1.0)
    assert feeder.command(True, 2, now + 1.0) == Reason.DECODED
    assert vehicle.mode == NodeMode.FAILSAFE


def test_arming_into_failsafe_starts_the_hold_at_the_command() -> None:
    """Armed into FAILSAFE at 10 s: the descent holds for hold_s = 2 s from then and then descends."""
    from mavts_swarmlink.failsafe_descent import DescentPhase
    vehicle = VehicleEndpoint(VehicleConfig(1))
    feeder = Feeder(vehicle)
    ticks(feeder, 0, 3, 1.0)
    assert feeder.command(True, 2, 10.0) == Reason.DECODED and vehicle.mode == NodeMode.FAILSAFE
    assert vehicle.descent.started_s == 10.0
    vehicle.hover_share.update(12.0, 10.0)
    hold_s = vehicle.config.descent.hold_s
    for now, phase in ((10.0 + hold_s - 0.05, DescentPhase.HOLD), (10.0 + hold_s + 0.05, DescentPhase.DESCENT)):
        vehicle.estimate(0.0, now)
        vehicle.failsafe_setpoint(now)  # the descent advances its phase as it computes the thrust
        assert vehicle.failsafe_phase(now) == phase


def test_the_streak_reads_zero_once_the_setpoints_are_no_longer_fresh() -> None:
    """ARMED -> FAILSAFE on the timeout: no consecutive valid tick is left (streak 0, at that very update);
    two ticks in FAILSAFE, then silence again: 0 once more."""
    vehicle = VehicleEndpoint(VehicleConfig(1, recovery_ticks=3))
    feeder = Feeder(vehicle)
    now = ticks(feeder, 0, 3, 1.0)
    assert feeder.command(True, 2, now) == Reason.DECODED and vehicle.mode == NodeMode.ARMED
    assert vehicle.update(now + 1.0) == NodeMode.FAILSAFE and vehicle.valid_streak == 0
    now = ticks(feeder, 10, 2, 3.0)
    assert vehicle.valid_streak == 2 and vehicle.update(now) == NodeMode.FAILSAFE
    assert vehicle.update(now + 1.0) == NodeMode.FAILSAFE and vehicle.valid_streak == 0


EXACT = dict(setpoint_timeout_s=0.0625, max_setpoint_age_s=0.015625, recovery_ticks=2)
"""Binary-exact times [s], so each bound can be met exactly."""


def test_each_time_bound_of_the_vehicle_is_inclusive() -> None:
    """A part exactly max_setpoint_age_s after its TICK is fresh; ticks exactly setpoint_timeout_s apart are
    consecutive; exactly setpoint_timeout_s after the last valid setpoint the vehicle is still ARMED."""
    vehicle = VehicleEndpoint(VehicleConfig(1, **EXACT))
    feeder = Feeder(vehicle)
    assert feeder.tick(7, 1.0, setpoint=False) == [Reason.DECODED]
    from mavts_swarmlink.frames import Setpoint, encode_setpoint
    parts = encode_setpoint(default_codec(), Setpoint(1, (1.0, 0, 0, 0), (0, 0, 0), 10.0), 7)
    assert [vehicle.handle(msg(f), 1.015625) for f in parts] == [Reason.DECODED] * 2
    assert vehicle.last_setpoint_tick == 7 and vehicle.last_valid_time_s == 1.015625
    assert feeder.tick(8, 1.078125) == [Reason.DECODED] * 3  # 0.0625 s after the last valid setpoint
    assert vehicle.valid_streak == 2
    assert feeder.command(True, 2, 1.078125) == Reason.DECODED and vehicle.mode == NodeMode.ARMED
    assert vehicle.output(1.140625).mode == NodeMode.ARMED
    assert vehicle.output(1.140625 + 2.0 ** -20).mode == NodeMode.FAILSAFE


def test_setpoint_parts_in_either_order_repeated_parts_and_counts() -> None:
    """SP_RATE before SP_ATT still delivers; a second SP_ATT before SP_RATE is a duplicate and not applied;
    ticks accepted, setpoints delivered and half-received ticks (incomplete) are counted exactly."""
    from mavts_swarmlink.frames import Setpoint, encode_setpoint
    codec = default_codec()
    vehicle = VehicleEndpoint(VehicleConfig(1))
    feeder = Feeder(vehicle)
    first = Setpoint(1, tilted(), (0.1, 0.2, 0.3), 12.0)
    att, rate = encode_setpoint(codec, first, 1)
    assert feeder.tick(1, 1.0, setpoint=False) == [Reason.DECODED]
    assert vehicle.handle(msg(rate), 1.001) == Reason.DECODED and vehicle.last_setpoint is None
    assert vehicle.handle(msg(att), 1.002) == Reason.DECODED
    got = vehicle.last_setpoint
    assert got.vehicle_id == 1 and got.quaternion_wxyz == pytest.approx(first.quaternion_wxyz, abs=3e-4)
    assert got.body_rate_rad_s == pytest.approx((0.1, 0.2, 0.3), abs=0.002 + 1e-12) and got.thrust_n == 12.0
    other = Setpoint(1, (0.0, 1.0, 0.0, 0.0), (-0.3, -0.2, -0.1), 5.0)
    other_att, _ = encode_setpoint(codec, other, 2)
    att2, rate2 = encode_setpoint(codec, first, 2)
    assert feeder.tick(2, 1.01, setpoint=False) == [Reason.DECODED]
    assert vehicle.handle(msg(att2), 1.011) == Reason.DECODED
    assert vehicle.handle(msg(other_att), 1.012) == Reason.DUPLICATE
    assert vehicle.handle(msg(rate2), 1.013) == Reason.DECODED
    assert vehicle.last_setpoint.quaternion_wxyz == got.quaternion_wxyz and vehicle.last_setpoint_tick == 2
    assert feeder.tick(3, 1.02) == [Reason.DECODED] * 3
    for tick in (4, 5):  # only the attitude part arrives: dropped when the next TICK comes
        assert feeder.tick(tick, 1.0 + tick / 100, setpoint=False) == [Reason.DECODED]
        assert vehicle.handle(msg(encode_setpoint(codec, first, tick)[0]), 1.001 + tick / 100) == Reason.DECODED
    assert feeder.tick(6, 1.06, setpoint=False) == [Reason.DECODED]
    assert vehicle.ticks_accepted == 6 and vehicle.setpoints_delivered == 3
    assert vehicle.counters[Reason.INCOMPLETE.value] == 2


def test_the_hover_share_filters_lifting_thrust_only_while_armed() -> None:
    """Disarmed setpoints leave the hover share unset; armed, it is the first lift, then the low-pass
    T += (T_new - T) dt / (tau + dt) with tau = 1 s (level attitude: lift = thrust)."""
    from mavts_swarmlink.frames import Setpoint
    vehicle = VehicleEndpoint(VehicleConfig(1, recovery_ticks=2))
    feeder = Feeder(vehicle)
    level = (1.0, 0.0, 0.0, 0.0)
    now = ticks(feeder, 0, 2, 1.0, setpoint=Setpoint(1, level, (0, 0, 0), 10.0))
    assert vehicle.hover_share.thrust_n is None
    assert feeder.command(True, 2, now) == Reason.DECODED and vehicle.mode == NodeMode.ARMED
    assert feeder.tick(2, 1.25, Setpoint(1, level, (0, 0, 0), 10.0)) == [Reason.DECODED] * 3
    assert vehicle.hover_share.thrust_n == 10.0
    assert feeder.tick(3, 1.26, Setpoint(1, level, (0, 0, 0), 20.0)) == [Reason.DECODED] * 3
    dt = 1.26 - 1.25
    assert vehicle.hover_share.thrust_n == pytest.approx(10.0 + 10.0 * dt / (1.0 + dt), rel=1e-12)


def test_leaving_failsafe_ramps_only_the_thrust_and_ends_on_the_setpoint_exactly() -> None:
    """Recovery with failsafe_thrust_fraction = 0.1 and a 0.25 s ramp (binary-exact times): halfway the
    thrust is 0.1 T + 0.5 (T - 0.1 T) with the setpoint's own attitude and rate; at the ramp's end the
    output is the received setpoint itself."""
    from mavts_swarmlink.frames import Setpoint
    config = VehicleConfig(1, **EXACT, reengage_ramp_s=0.25, failsafe_thrust_fraction=0.1)
    vehicle = VehicleEndpoint(config)
    feeder = Feeder(vehicle)
    setpoint = Setpoint(1, tilted(), (0.1, 0.2, 0.3), 5.04)
    now = ticks(feeder, 0, 2, 1.0, setpoint=setpoint)
    assert feeder.command(True, 2, now) == Reason.DECODED and vehicle.mode == NodeMode.ARMED
    assert vehicle.update(1.5) == NodeMode.FAILSAFE
    step = 2.0 ** -7
    start = ticks(feeder, 10, 2, 2.0, step, setpoint)  # the second tick re-engages
    assert vehicle.mode == NodeMode.ARMED
    thrust = vehicle.last_setpoint.thrust_n
    ticks(feeder, 12, 16, start + step, step, setpoint)
    halfway = vehicle.output(start + 0.125).setpoint
    last = vehicle.last_setpoint
    assert (halfway.vehicle_id, halfway.quaternion_wxyz, halfway.body_rate_rad_s) == \
        (1, last.quaternion_wxyz, last.body_rate_rad_s)
    assert halfway.thrust_n == pytest.approx(0.1 * thrust + 0.5 * 0.9 * thrust, rel=1e-12)
    ticks(feeder, 28, 16, start + 17 * step, step, setpoint)
    end = vehicle.output(start + 0.25)
    assert end.mode == NodeMode.ARMED and end.setpoint == vehicle.last_setpoint and end.setpoint.thrust_n == thrust


def test_the_failsafe_without_a_time_ignores_a_velocity_estimate() -> None:
    """``failsafe_setpoint()`` (no time) after an estimate: the thrust fraction of the last thrust."""
    from mavts_swarmlink.frames import Setpoint
    vehicle = VehicleEndpoint(VehicleConfig(1))
    vehicle.last_setpoint = Setpoint(1, (1.0, 0.0, 0.0, 0.0), (0.1, 0.2, 0.3), 20.0)
    vehicle.hover_share.update(15.0, 0.0)
    vehicle.estimate(0.2, 1.0, height_z_m=-2.0)
    assert vehicle.failsafe_setpoint() == Setpoint(1, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.9 * 20.0)


def test_the_failsafe_descent_follows_the_vehicles_own_height() -> None:
    """Entered at z = -2 m; 50 ms later at z = -1.9 m (sank 0.1 m): the descent's thrust with that height,
    which the height term raises above the thrust without it."""
    from mavts_swarmlink.failsafe_descent import FailsafeDescent
    from mavts_swarmlink.frames import Setpoint
    config = VehicleConfig(1)
    vehicle = VehicleEndpoint(config)
    vehicle.last_setpoint = Setpoint(1, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 20.0)
    vehicle.hover_share.update(15.0, 0.0)
    vehicle.descent.start(0.5)
    reference, without_height = FailsafeDescent(config.descent), FailsafeDescent(config.descent)
    reference.start(0.5)
    without_height.start(0.5)
    for now, z in ((1.0, -2.0), (1.05, -1.9)):
        vehicle.estimate(0.0, now, height_z_m=z)
        expected = reference.thrust_n(15.0, 0.0, now, config.max_thrust_n, z)
        assert vehicle.failsafe_setpoint(now).thrust_n == expected
    assert expected > without_height.thrust_n(15.0, 0.0, 1.05, config.max_thrust_n) + 0.1


def test_the_vehicle_refuses_an_error_frame_carrying_a_valid_frame() -> None:
    vehicle = VehicleEndpoint(VehicleConfig(1))
    frame = encode_heartbeat(default_codec(), Heartbeat(LOAD_NODE_ID, Health.NOMINAL, NodeMode.ARMED, 1), 0)
    assert vehicle.handle(msg(frame, is_error_frame=True), 1.0) == Reason.UNKNOWN_ID
    assert vehicle.load_heartbeat is None


def test_health_is_advisory_only_after_a_rejected_frame_until_the_next_heartbeat() -> None:
    """Decoded and ignored frames keep a disarmed vehicle NOMINAL; a corrupt one makes it ADVISORY until its
    heartbeat is built."""
    from mavts_swarmlink.frames import Setpoint, encode_setpoint
    vehicle = VehicleEndpoint(VehicleConfig(1))
    feeder = Feeder(vehicle)
    assert feeder.tick(1, 1.0) == [Reason.DECODED] * 3
    for frame in encode_setpoint(default_codec(), Setpoint(2, (1.0, 0, 0, 0), (0, 0, 0), 1.0), 1):
        assert vehicle.handle(msg(frame), 1.0) == Reason.IGNORED
    assert vehicle.health(1.0) == Health.NOMINAL
    frame_id, data = setpoint_frames(2, Setpoint(1, (1.0, 0, 0, 0), (0, 0, 0), 1.0))[0]
    assert vehicle.handle(msg((frame_id, bytes([data[0] ^ 1]) + data[1:])), 1.01) == Reason.CORRUPT
    assert vehicle.health(1.01) == Health.ADVISORY
    vehicle.heartbeat_frames(1.01)
    assert vehicle.health(1.01) == Health.NOMINAL

"""The vehicle-side failsafe descent (``mavts_swarmlink.failsafe_descent`` and ``VehicleEndpoint``'s failsafe),
ROS-free: hold, descent on the vertical-velocity loop, landed and thrust off; the thrust-fraction fallback
without a velocity estimate; the ramp back to the controller's thrust; each vehicle's own height profile.
The HIL rows that rely on it are in ``test_faults_hil``."""
from __future__ import annotations

import itertools
import math
from contextlib import ExitStack

import pytest
from mavts_swarmlink.bus import BusConfig, open_bus
from mavts_swarmlink.failsafe_descent import DescentConfig, DescentPhase, FailsafeDescent
from mavts_swarmlink.frames import Setpoint
from mavts_swarmlink.load_link import LinkConfig, LoadLink
from mavts_swarmlink.protocol import (FAILSAFE_ACCEL_LIMIT_M_S2, FAILSAFE_DESCENT_RATE_M_S, FAILSAFE_HOLD_S,
                                      FAILSAFE_LANDED_S, FAILSAFE_THRUST_FRACTION, GRAVITY_M_S2, RECOVERY_TICKS,
                                      REENGAGE_RAMP_S, SETPOINT_TIMEOUT_S, NodeMode)
from mavts_swarmlink.vehicle_endpoint import VehicleConfig, VehicleEndpoint, vertical_fraction

DT = 0.01
TILT = (math.cos(0.1), math.sin(0.1), 0.0, 0.0)  # 0.2 rad roll: e3'Re3 = cos 0.2
_channels = itertools.count()


def armed_vehicle(stack: ExitStack, thrust_n: float = 18.0, seconds: float = 3.0) -> tuple[VehicleEndpoint, float]:
    """A vehicle fed ``seconds`` of valid 100 Hz ticks at ``thrust_n`` with a 0.2 rad tilt; (it, now)."""
    config = BusConfig(interface="virtual", channel=f"faults-hil-{next(_channels)}")
    link = LoadLink(LinkConfig(vehicle_ids=(1,)), bus=stack.enter_context(open_bus(config)))
    vehicle = VehicleEndpoint(VehicleConfig(1), bus=stack.enter_context(open_bus(config)))
    now = 0.0
    for step in range(int(round(seconds / DT))):
        now = round(now + DT, 9)
        link.send_tick([Setpoint(1, TILT, (0.0, 0.0, 0.0), thrust_n)], now)
        vehicle.poll(now)
        vehicle.estimate(0.0, now)
        if step == 20:
            link.send_command(True, 2, now)
    assert vehicle.output(now).mode == NodeMode.ARMED
    return vehicle, now


def test_failsafe_holds_then_descends_on_the_hover_share_and_switches_off_landed() -> None:
    with ExitStack() as stack:
        vehicle, now = armed_vehicle(stack)
        # The lifting part of the tilted thrust (CAN quantisation of the attitude aside) is the weight share.
        assert vehicle.hover_share.thrust_n == pytest.approx(18.0 * math.cos(0.2), rel=1e-3)
        hover = vehicle.hover_share.thrust_n
        # A simulated vertical channel: z down, the vehicle's own thrust against its hover share.
        v_z, t, phases = 0.0, now, {}
        while t < now + 12.0:
            t = round(t + DT, 9)
            vehicle.estimate(v_z, t)
            out = vehicle.output(t)
            phases.setdefault(vehicle.failsafe_phase(t), t)
            assert out.mode == NodeMode.FAILSAFE or t - now <= SETPOINT_TIMEOUT_S + DT
            if out.mode == NodeMode.FAILSAFE:
                assert out.setpoint.quaternion_wxyz[1:3] == (0.0, 0.0), "level in the failsafe"
            landed = phases.get(DescentPhase.DESCENT) and t - phases[DescentPhase.DESCENT] > 4.5
            lift = out.setpoint.thrust_n * vertical_fraction(out.setpoint.quaternion_wxyz)
            v_z = 0.0 if landed else v_z + DT * GRAVITY_M_S2 * (1.0 - lift / hover)
            if t < now + FAILSAFE_HOLD_S:
                assert abs(v_z) < 1e-3, "hover share: no sink while holding"
            if 3.5 < t - now - FAILSAFE_HOLD_S < 4.5:  # seven time constants of the profile and its loop
                assert v_z == pytest.approx(FAILSAFE_DESCENT_RATE_M_S, abs=0.02)
        assert phases[DescentPhase.HOLD] == pytest.approx(now + SETPOINT_TIMEOUT_S, abs=2 * DT)
        assert phases[DescentPhase.DESCENT] - phases[DescentPhase.HOLD] == pytest.approx(FAILSAFE_HOLD_S, abs=2 * DT)
        assert DescentPhase.LANDED in phases and vehicle.output(t).setpoint.thrust_n == 0.0


def test_descent_thrust_is_bounded_and_falls_back_without_a_velocity_estimate() -> None:
    descent = FailsafeDescent(DescentConfig())
    descent.start(0.0)
    hover = 17.5
    assert descent.thrust_n(hover, 5.0, 0.1, 33.0) == pytest.approx(hover * (1 + FAILSAFE_ACCEL_LIMIT_M_S2 / GRAVITY_M_S2))
    assert descent.thrust_n(hover, -5.0, 0.1, 33.0) == pytest.approx(hover * (1 - FAILSAFE_ACCEL_LIMIT_M_S2 / GRAVITY_M_S2))
    with ExitStack() as stack:
        vehicle, now = armed_vehicle(stack, thrust_n=12.0)
        later = now + 0.5  # the estimate is older than its 0.1 s bound
        assert vehicle.output(later).mode == NodeMode.FAILSAFE and vehicle.failsafe_phase(later) is None
        assert vehicle.output(later).setpoint.thrust_n == pytest.approx(FAILSAFE_THRUST_FRACTION * 12.0)
    for bad, message in (({"landed_speed_m_s": 0.6}, "below the descent rate"),
                         ({"accel_limit_m_s2": 10.0}, "below g"), ({"hold_s": -1.0}, "hold_s")):
        with pytest.raises(ValueError, match=message):
            DescentConfig(**bad)
    assert FAILSAFE_LANDED_S > 0.0


def test_leaving_the_failsafe_ramps_the_thrust_to_the_controllers() -> None:
    config = BusConfig(interface="virtual", channel=f"faults-hil-{next(_channels)}")
    with ExitStack() as stack:
        link = LoadLink(LinkConfig(vehicle_ids=(1,)), bus=stack.enter_context(open_bus(config)))
        vehicle = VehicleEndpoint(VehicleConfig(1), bus=stack.enter_context(open_bus(config)))
        now, thrusts, modes = 0.0, [], []
        for step in range(400):  # 1.5 s armed at 18 N, 0.5 s silent, then 30 N
            now = round(now + DT, 9)
            if not 150 <= step < 200:
                link.send_tick([Setpoint(1, TILT, (0.0, 0.0, 0.0), 18.0 if step < 150 else 30.0)], now)
            if step == 20:
                link.send_command(True, 2, now)
            vehicle.poll(now)
            vehicle.estimate(0.0, now)
            out = vehicle.output(now)
            thrusts.append(out.setpoint.thrust_n if out.setpoint is not None else 0.0)
            modes.append(out.mode)
        back = next(i for i in range(200, 400) if modes[i] == NodeMode.ARMED)
        assert back - 200 == RECOVERY_TICKS - 1, "re-engaged on the tenth valid tick"
        steps = [abs(b - a) for a, b in zip(thrusts[back - 1:], thrusts[back:])]
        ramp_ticks = REENGAGE_RAMP_S / DT
        assert max(steps) <= (30.0 - thrusts[back - 1]) / ramp_ticks + 1e-6
        assert thrusts[back + int(ramp_ticks) + 1] == pytest.approx(30.0, abs=0.01)


def test_the_vertical_velocity_of_a_joint_includes_the_load_rotation() -> None:
    from mavts_swarmlink.failsafe_descent import attachment_vertical_velocity
    level = (1.0, 0.0, 0.0, 0.0)
    assert attachment_vertical_velocity(level, (0.0, 0.0, 0.5), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                        (0.4, 0.0, 0.0)) == pytest.approx(0.5)
    # Rolling about +y at 0.1 rad/s moves the joint at +x along -z ({E}: z down): (ω × r)_z = -ω_y r_x.
    assert attachment_vertical_velocity(level, (0.0, 0.0, 0.0), (0.0, 0.1, 0.0), (0.0, 0.0, 0.0),
                                        (0.4, 0.0, 0.0)) == pytest.approx(-0.04)
    yawed = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))  # 90 deg about z: body x -> world y
    assert attachment_vertical_velocity(yawed, (0.0, 0.0, 0.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.0),
                                        (0.4, 0.0, 0.0)) == pytest.approx(0.0, abs=1e-12)
    assert attachment_vertical_velocity(yawed, (0.0, 0.0, 0.0), (0.0, 0.1, 0.0), (0.0, 0.0, 0.0),
                                        (0.4, 0.0, 0.0)) == pytest.approx(-0.04)


def test_following_its_own_height_profile_brings_a_sinking_corner_back() -> None:
    from mavts_swarmlink.protocol import FAILSAFE_HEIGHT_GAIN_1_S, FAILSAFE_VELOCITY_GAIN_1_S
    descent = FailsafeDescent(DescentConfig())
    descent.start(0.0)
    hover = 17.5
    assert descent.thrust_n(hover, 0.0, 0.0, 33.0, height_z_m=-1.2) == pytest.approx(hover)  # the profile starts here
    # 0.1 m below its profile (z down: larger z) and not moving: more thrust, by k_v k_z 0.1 m / g.
    lifted = descent.thrust_n(hover, 0.0, 0.5, 33.0, height_z_m=-1.1)
    assert lifted == pytest.approx(hover * (1 + FAILSAFE_VELOCITY_GAIN_1_S * FAILSAFE_HEIGHT_GAIN_1_S * 0.1
                                            / GRAVITY_M_S2))
    # In the descent the profile follows the velocity loop's response towards the stated rate: on it, the share.
    t, k_v, rate = FAILSAFE_HOLD_S + 1.0, FAILSAFE_VELOCITY_GAIN_1_S, FAILSAFE_DESCENT_RATE_M_S
    v_profile = rate * (1.0 - math.exp(-k_v))
    on_profile = -1.2 + rate * (1.0 - (1.0 - math.exp(-k_v)) / k_v)
    assert descent.thrust_n(hover, v_profile, t, 33.0, height_z_m=on_profile) == pytest.approx(hover)

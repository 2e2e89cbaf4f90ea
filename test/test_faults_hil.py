"""Node and link rows of the fault table.

* offline: the vehicle-side failsafe descent (hold, descent on the vertical-velocity loop, landed, thrust off;
  the thrust-fraction fallback without a velocity estimate) and the decision logic's reaction to a vehicle
  marked offline;
* in the node graph (``slow``, ``ros``): the rows themselves, each one HIL flight judged from its recording.
"""
from __future__ import annotations

import itertools
import json
import math
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import pytest
from mavts_bringup.faults.model import FaultContext
from mavts_controller.decision import DecisionLimits, DecisionLogic, FlightMode
from mavts_controller.state import LoadState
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


def _state(z_m: float) -> LoadState:
    return LoadState(position_m=np.array([0.0, 0.0, z_m]), rotation=np.eye(3), velocity_m_s=np.zeros(3),
                     angular_velocity_rad_s=np.zeros(3))


def test_decision_holds_then_lands_when_a_vehicle_goes_offline() -> None:
    logic = DecisionLogic(limits=DecisionLimits(tilt_cos_band=(0.9, 1.0), takeoff_height_m=1.0, offline_hold_s=2.0))
    logic.update_state(_state(0.0))
    assert logic.request_mode(FlightMode.TAKEOFF).accepted
    assert logic.set_goal([0.5, 0.0, -1.0], np.eye(3)).accepted
    logic.update_state(_state(-1.0))
    assert logic.mode == FlightMode.FLIGHT
    assert logic.update_link(frozenset(), 10.0) is None
    hold = logic.update_link(frozenset({2}), 10.0)
    assert hold.accepted and "FLIGHT -> HOLD" in hold.reason and "[2]" in hold.reason
    assert logic.mode == FlightMode.HOLD
    assert list(logic.reference().position_m) == [0.0, 0.0, -1.0], "holds where the load is"
    assert logic.update_link(frozenset({2}), 11.9) is None
    refused = logic.request_mode(FlightMode.FLIGHT)
    assert not refused.accepted and "offline" in refused.reason
    land = logic.update_link(frozenset({2}), 12.0)
    assert land.accepted and "HOLD -> LANDING" in land.reason and logic.mode == FlightMode.LANDING
    assert logic.update_link(frozenset(), 13.0) is None and logic.mode == FlightMode.LANDING


# ----------------------------------------------------------------------------- the rows in the node graph
def _installed(env: dict[str, str]) -> None:
    """Fail, saying how to install it, when an executable of the graph is missing."""
    from support.processes import installed_executable
    for package, executable in (("mavts_plant", "plant"), ("mavts_controller", "controller"),
                                ("mavts_controller", "decision"), ("mavts_swarmlink", "swarmlink_hil")):
        installed_executable(env, package, executable)


def _run_row(module: str, ros_env: dict[str, str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
             run: str = "run") -> dict:
    """Run the row ``run`` of ``mavts_bringup.faults.<module>`` in the test's ROS domain; its observations, it held."""
    import importlib

    from ros_harness import rclpy  # noqa: F401 - the harness is a ROS client; fails saying why without rclpy
    _installed(ros_env)
    for key in ("ROS_DOMAIN_ID", "AMENT_PREFIX_PATH", "ROS_AUTOMATIC_DISCOVERY_RANGE", "PYTHONPATH",
                "LD_LIBRARY_PATH"):
        if key in ros_env:
            monkeypatch.setenv(key, ros_env[key])
    result = getattr(importlib.import_module(f"mavts_bringup.faults.{module}"), run)(FaultContext(out_dir=tmp_path,
                                                                                                 seed=1))
    seen = json.loads((tmp_path / "observations.json").read_text())
    assert result.passed, (result.detail, json.dumps(seen, indent=1)[:4000])
    assert seen["failures"] == []
    return seen


@pytest.mark.slow
@pytest.mark.ros
def test_controller_stops_failsafe_recovery_and_descent(ros_env: dict[str, str], tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    from mavts_bringup.faults import hil_node
    seen = _run_row("hil_node", ros_env, tmp_path, monkeypatch)
    for freeze in seen["freezes"]:
        assert max(freeze["vehicle_failsafe_after_s"].values()) <= hil_node.DETECTION_BOUND_S
        assert freeze["link_stale_after_s"] <= hil_node.DETECTION_BOUND_S
        if freeze["cont_s"] is not None:
            assert freeze["valid_ticks_before_reengage"] >= RECOVERY_TICKS
            assert freeze["reengaged_after_s"] <= hil_node.REENGAGE_BOUND_S
            assert freeze["max_height_change_m"] <= hil_node.HOLD_BAND_M
    descent = seen["descent"]
    assert abs(descent["descent_rate_mean_m_s"] - FAILSAFE_DESCENT_RATE_M_S) <= hil_node.RATE_BAND_M_S
    assert descent["touchdown_speed_m_s"] <= FAILSAFE_DESCENT_RATE_M_S + hil_node.RATE_BAND_M_S
    assert descent["tilt_cos_min"] >= hil_node.TILT_COS_MIN and descent["commands_level"]
    assert descent["motors_off_after_touchdown_s"] is not None


@pytest.mark.slow
@pytest.mark.ros
def test_a_silent_vehicle_is_marked_offline_and_the_load_lands(ros_env: dict[str, str], tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    from mavts_bringup.faults import hil_link
    seen = _run_row("hil_link", ros_env, tmp_path, monkeypatch)
    assert seen["offline_after_s"] <= hil_link.DETECTION_BOUND_S and seen["others_always_online"]
    assert seen["event_after_s"] is not None
    assert seen["hold_after_offline_s"] <= hil_link.REACTION_BOUND_S
    assert abs(seen["landing_after_offline_s"] - hil_link.OFFLINE_HOLD_S) <= hil_link.LANDING_BAND_S
    assert seen["landed_from_hold_m"] <= hil_link.LANDED_HORIZONTAL_M
    assert seen["online_again_after_s"] <= hil_link.BACK_ONLINE_BOUND_S


def _height_kept_while_the_failsafe_holds(seen: dict) -> None:
    """The load keeps its hover height while the vehicles' failsafe is in its hold phase; an outage longer
    than ``FAILSAFE_HOLD_S`` lets it descend at the failsafe's rate (to the ground, at most), never fall."""
    from mavts_bringup.faults.hil_flight import GOAL_M
    from mavts_bringup.faults.hil_node import RATE_BAND_M_S
    hover_m = -GOAL_M[2]
    descended_m = max(0.0, seen["setpoints_again_after_s"] - FAILSAFE_HOLD_S) * (FAILSAFE_DESCENT_RATE_M_S
                                                                                + RATE_BAND_M_S)
    assert seen["min_height_m"] >= min(hover_m - 0.2, hover_m - descended_m - 0.2), seen
    assert seen["min_height_m"] > -0.01, "below the ground"


@pytest.mark.slow
@pytest.mark.ros
def test_a_restarted_controller_starts_from_the_measured_state(ros_env: dict[str, str], tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    from mavts_bringup.faults import hil_restart
    seen = _run_row("hil_restart", ros_env, tmp_path, monkeypatch)
    assert seen["failsafe_after_s"] <= hil_restart.DETECTION_BOUND_S
    assert seen["max_thrust_step_n"] <= hil_restart.THRUST_JUMP_BOUND_N
    assert seen["motors_off_tracked_airborne"] == 0, "motors off with the load airborne"
    assert seen["motors_off_setpoints_after_restart"] == 0, "motors-off setpoints sent with the load airborne"
    assert seen["says_nominal_from_measured_state"]
    assert seen["nominal_start_offset_m"] <= hil_restart.NOMINAL_START_BOUND_M
    _height_kept_while_the_failsafe_holds(seen)
    assert seen["final_goal_error_m"] <= 0.15
    assert seen["tilt_cos_min"] >= hil_restart.TILT_COS_MIN


@pytest.mark.slow
def test_a_restarted_swarmlink_node_is_bridged_by_the_failsafe(ros_env: dict[str, str], tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    from mavts_bringup.faults import hil_restart
    seen = _run_row("hil_restart", ros_env, tmp_path, monkeypatch, run="run_swarmlink")
    assert seen["can"].startswith("socketcan:vcan0" if hil_restart.VCAN_DEVICE.exists() else "mavts_tcp:")
    assert seen["failsafe_seen_on"] == "bus" and seen["bus_watch"]["status_frames"] > 0
    assert seen["failsafe_after_s"] <= hil_restart.DETECTION_BOUND_S
    assert seen["max_thrust_step_n"] <= hil_restart.THRUST_JUMP_BOUND_N
    assert seen["motors_off_tracked_airborne"] == 0, "motors off with the load airborne"
    _height_kept_while_the_failsafe_holds(seen)
    assert seen["final_goal_error_m"] <= 0.15
    assert seen["tilt_cos_min"] >= hil_restart.TILT_COS_MIN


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


def test_the_fault_doc_states_the_failsafe_numbers_of_the_code() -> None:
    from mavts_swarmlink.protocol import (FAILSAFE_HEIGHT_GAIN_1_S, FAILSAFE_LANDED_SPEED_M_S, FAILSAFE_VELOCITY_GAIN_1_S,
                                          HOVER_SHARE_TIME_CONSTANT_S, OFFLINE_TIMEOUT_S)
    doc = (Path(__file__).resolve().parent.parent / "mavts_bringup" / "docs" / "faults.md").read_text()
    for text in (f"`v_profile = 0` for the first {FAILSAFE_HOLD_S:g} s (`FAILSAFE_HOLD_S`)",
                 f"`v_profile = {FAILSAFE_DESCENT_RATE_M_S:g} m/s` down\n  (`FAILSAFE_DESCENT_RATE_M_S`)",
                 f"`k_z = {FAILSAFE_HEIGHT_GAIN_1_S:g} 1/s`",
                 f"`k_v = {FAILSAFE_VELOCITY_GAIN_1_S:g} 1/s`",
                 f"`a_max = {FAILSAFE_ACCEL_LIMIT_M_S2 / GRAVITY_M_S2:g} g`",
                 f"a low-pass ({HOVER_SHARE_TIME_CONSTANT_S:g} s)",
                 f"slower than {FAILSAFE_LANDED_SPEED_M_S:g} m/s for {FAILSAFE_LANDED_S:g} s",
                 f"over {REENGAGE_RAMP_S:g} s\n  (`REENGAGE_RAMP_S`)",
                 f"{FAILSAFE_THRUST_FRACTION:g} × its last\n  thrust",
                 f"after `offline_hold_s`\n({DecisionLimits().offline_hold_s:g} s)",
                 f"3 missed heartbeats ({OFFLINE_TIMEOUT_S:g} s)"):
        assert text in doc, text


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

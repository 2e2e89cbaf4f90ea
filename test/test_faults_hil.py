"""Node and link rows of the fault table.

* offline: the decision logic's reaction to a vehicle marked offline, and the fault doc's failsafe numbers
  (the vehicle-side failsafe descent itself: ``test_failsafe_descent``);
* in the node graph (``slow``, ``ros``): the rows themselves, each one HIL flight judged from its recording.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mavts_bringup.faults.model import FaultContext
from mavts_controller.decision import DecisionLimits, DecisionLogic, FlightMode
from mavts_controller.state import LoadState
from mavts_swarmlink.protocol import (FAILSAFE_ACCEL_LIMIT_M_S2, FAILSAFE_DESCENT_RATE_M_S, FAILSAFE_HOLD_S,
                                      FAILSAFE_LANDED_S, FAILSAFE_THRUST_FRACTION, GRAVITY_M_S2, RECOVERY_TICKS,
                                      REENGAGE_RAMP_S)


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


def _restart_rows(heights_m: list[tuple[float, float]], thrusts_n: list[tuple[float, float]]) -> dict:
    """Recorded rows of the restart row: load heights and one vehicle's commanded thrust, (time [s], value)."""
    from types import SimpleNamespace as Msg
    state = [(t, Msg(pose=Msg(position=Msg(x=0.0, y=0.0, z=-h), orientation=Msg(x=0.0, y=0.0)))) for t, h in heights_m]
    commands = [(t, Msg(tick=0, setpoints=[Msg(thrust_n=f)])) for t, f in thrusts_n]
    return {"plant/vehicle_commands": commands, "load/state": state, "vehicles/telemetry": [],
            "controller/setpoints": [], "controller/status": [], "controller/nominal": []}


def test_a_thrust_step_counts_in_flight_only_with_the_load_in_the_air_on_both_sides() -> None:
    """A touchdown inside a gap of the recorded states (a loaded recorder misses best-effort samples): the
    motors-off step there is on the ground, not in flight; a step with the load up on both sides is in flight."""
    from mavts_bringup.faults.hil_restart import _analyse
    heights = [(0.01 * k, 1.0) for k in range(100)] + [(1.0, 0.03)] + [(1.5, 0.3), (1.6, 0.4)]
    thrusts = [(0.01 * k, 14.0 if k < 120 else 0.0 if k < 155 else 0.5) for k in range(161)]
    seen = _analyse(_restart_rows(heights, thrusts), kill_s=0.0, restart_s=None)
    assert seen["max_thrust_step_on_ground_n"] == pytest.approx(14.0), "motors off between 0.03 m and a gap"
    assert seen["max_thrust_step_n"] == pytest.approx(0.5) and seen["load_state_largest_gap_s"] == pytest.approx(0.5)
    thrusts[51:51] = [(0.505, 5.0), (0.507, 8.0)]
    seen = _analyse(_restart_rows(heights, thrusts), kill_s=0.0, restart_s=None)
    assert seen["max_thrust_step_n"] == pytest.approx(9.0) and seen["max_thrust_step_after_kill_s"] == pytest.approx(0.505)
    assert seen["max_thrust_step_heights_m"] == (1.0, 1.0)
    assert seen["command_stalls"] == 0 and seen["longest_command_stall_s"] is None


def test_a_thrust_change_across_a_stall_of_the_flight_controllers_is_reported_not_judged_per_command() -> None:
    """The flight controllers' hand-back ramp runs on the clock: a 0.3 s stall of their process skips it, and
    the change across the stall is reported with the stall; changes between commands close together are judged."""
    from mavts_bringup.faults.hil_restart import COMMAND_GAP_S, _analyse
    from mavts_swarmlink.nodes.vehicle_bridge_node import PARAMETERS
    assert COMMAND_GAP_S == 2.0 * next(p.default for p in PARAMETERS if p.name == "keepalive_s")
    heights = [(0.01 * k, 1.0) for k in range(300)]
    thrusts = [(0.01 * k, 1.0) for k in range(100)] + [(1.0 + COMMAND_GAP_S + 0.2, 14.0), (1.31, 14.5)]
    seen = _analyse(_restart_rows(heights, thrusts), kill_s=0.0, restart_s=None)
    assert seen["max_thrust_step_n"] == pytest.approx(0.5)
    assert seen["command_stalls"] == 1 and seen["max_thrust_change_across_stall_n"] == pytest.approx(13.0)
    assert seen["longest_command_stall_s"] == pytest.approx(COMMAND_GAP_S + 0.21)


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
    than ``FAILSAFE_HOLD_S`` lets it descend at the failsafe's rate (to the ground, at most), never fall.
    The outage lasts until the vehicles take the setpoints back (re-engaged), which on a loaded machine can
    be a second after the restarted node first publishes them (discovery)."""
    from mavts_bringup.faults.hil_flight import GOAL_M
    from mavts_bringup.faults.hil_node import RATE_BAND_M_S
    hover_m = -GOAL_M[2]
    descended_m = max(0.0, seen["reengaged_after_s"] - FAILSAFE_HOLD_S) * (FAILSAFE_DESCENT_RATE_M_S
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
    assert seen["nominal_at_reengage_offset_m"] <= hil_restart.NOMINAL_START_BOUND_M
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
    assert seen["nominal_at_reengage_offset_m"] <= hil_restart.NOMINAL_START_BOUND_M
    _height_kept_while_the_failsafe_holds(seen)
    assert seen["final_goal_error_m"] <= 0.15
    assert seen["tilt_cos_min"] >= hil_restart.TILT_COS_MIN


def test_the_fault_doc_states_the_failsafe_numbers_of_the_code() -> None:
    from mavts_swarmlink.protocol import (FAILSAFE_HEIGHT_GAIN_1_S, FAILSAFE_LANDED_SPEED_M_S, FAILSAFE_VELOCITY_GAIN_1_S,
                                          HOVER_SHARE_TIME_CONSTANT_S, OFFLINE_TIMEOUT_S)
    from mavts_bringup.faults.hil_restart import COMMAND_GAP_S
    doc = (Path(__file__).resolve().parent.parent / "mavts_bringup" / "docs" / "faults.md").read_text()
    for text in (f"Commands more than {COMMAND_GAP_S:g} s apart",f"`v_profile = 0` for the first {FAILSAFE_HOLD_S:g} s (`FAILSAFE_HOLD_S`)",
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



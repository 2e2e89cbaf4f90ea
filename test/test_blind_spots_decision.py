"""Goal validation and the mode machine at their edges: closed bounds, the limits' own checks, offline vehicles."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from mavts_controller.decision import (QUATERNION_NORM_TOLERANCE, DecisionLimits, DecisionLogic, FlightMode,
                                       Obstacle, goal_violation, rotation_from_goal_quaternion)
from mavts_controller.state import LoadState

LIMITS = DecisionLimits(tilt_cos_band=(0.8, 0.85), workspace_min_m=(-5.0, -6.0, -7.0),
                        workspace_max_m=(5.0, 6.0, 7.0), obstacles=(Obstacle((0.0, 3.0, 0.0), 1.0),),
                        obstacle_margin_m=0.5, offline_hold_s=2.0, joystick_deadband=0.1)


def tilt_about_x(cos_tilt: float) -> np.ndarray:
    s = math.sqrt(1.0 - cos_tilt * cos_tilt)
    return np.array([[1.0, 0.0, 0.0], [0.0, cos_tilt, -s], [0.0, s, cos_tilt]])


GOAL_R = tilt_about_x(0.825)


def state(position_m: tuple[float, float, float]) -> LoadState:
    return LoadState(position_m=position_m, rotation=GOAL_R, velocity_m_s=(0.0, 0.0, 0.0),
                     angular_velocity_rad_s=(0.0, 0.0, 0.0))


@pytest.mark.parametrize("cos_tilt", [0.8, 0.85])
def test_the_tilt_band_is_closed(cos_tilt: float) -> None:
    assert goal_violation((0.0, 0.0, 0.0), tilt_about_x(cos_tilt), LIMITS) is None
    outside = cos_tilt - 1e-9 if cos_tilt == 0.8 else cos_tilt + 1e-9
    assert "tilt band" in goal_violation((0.0, 0.0, 0.0), tilt_about_x(outside), LIMITS)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_the_workspace_is_closed_on_every_axis(axis: int) -> None:
    for bound, step in ((LIMITS.workspace_min_m, -1e-9), (LIMITS.workspace_max_m, 1e-9)):
        p = np.zeros(3)
        p[axis] = bound[axis]
        assert goal_violation(p, GOAL_R, LIMITS) is None
        p[axis] += step
        assert f"{'xyz'[axis]} = " in goal_violation(p, GOAL_R, LIMITS)


def test_the_obstacle_margin_is_the_least_clearance_allowed() -> None:
    assert goal_violation((0.0, 3.0 - 1.5, 0.0), GOAL_R, LIMITS) is None  # clearance exactly 0.5 m
    reason = goal_violation((0.0, 3.0 - 1.49, 0.0), GOAL_R, LIMITS)
    assert "obstacles[0]" in reason and "0.490 m" in reason


@pytest.mark.parametrize("changes", [dict(tilt_cos_band=(-1.0, 1.0)), dict(tilt_cos_band=(0.9, 0.9)),
                                     dict(vertical_lead_m=1e-6), dict(joystick_deadband=0.0),
                                     dict(joystick_deadband=0.999), dict(obstacles=(Obstacle((0, 0, 0), 1e-6),)),
                                     *[{name: 0.0} for name in ("obstacle_margin_m", "takeoff_height_m",
                                                                "position_tolerance_m", "offline_hold_s")]])
def test_limits_on_their_edge_are_accepted(changes: dict) -> None:
    dataclasses.replace(LIMITS, **changes)


@pytest.mark.parametrize("changes, field", [
    (dict(tilt_cos_band=(-1.000001, 0.5)), "tilt_cos_band"), (dict(tilt_cos_band=(0.5, 1.000001)), "tilt_cos_band"),
    (dict(tilt_cos_band=(0.9, 0.8)), "tilt_cos_band"),
    (dict(workspace_min_m=(5.0, -6.0, -7.0)), "workspace_min_m"),
    (dict(vertical_lead_m=0.0), "vertical_lead_m"), (dict(vertical_lead_m=math.inf), "vertical_lead_m"),
    (dict(joystick_deadband=1.0), "joystick_deadband"), (dict(joystick_deadband=-1e-9), "joystick_deadband"),
    (dict(obstacles=(Obstacle((0, 0, 0), 0.0),)), "obstacles[0].radius_m"),
    (dict(offline_hold_s=-1e-9), "offline_hold_s"), (dict(landed_speed_m_s=math.nan), "landed_speed_m_s"),
    (dict(joystick_max_speed_m_s=math.inf), "joystick_max_speed_m_s")])
def test_limits_past_their_edge_are_refused_naming_the_field(changes: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        dataclasses.replace(LIMITS, **changes)


def test_the_quaternion_norm_tolerance_is_its_stated_value() -> None:
    q = np.array([0.9, 0.1, -0.3, 0.2])
    q /= np.linalg.norm(q)
    R = rotation_from_goal_quaternion(q * (1.0 + 0.9 * QUATERNION_NORM_TOLERANCE))
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R, rotation_from_goal_quaternion(q), atol=1e-12)
    with pytest.raises(ValueError, match="unit quaternion"):
        rotation_from_goal_quaternion(q * (1.0 + 1.1 * QUATERNION_NORM_TOLERANCE))


def flying() -> DecisionLogic:
    logic = DecisionLogic(limits=LIMITS)
    logic.update_state(state((0.0, 0.0, 4.0)))
    assert logic.request_mode(FlightMode.TAKEOFF).accepted
    logic.update_state(state((0.0, 0.0, 2.0)))
    assert logic.mode == FlightMode.HOLD
    assert logic.set_goal((1.0, 0.0, 0.0), GOAL_R).accepted
    assert logic.request_mode(FlightMode.FLIGHT).accepted
    return logic


def test_no_take_off_or_flight_while_a_vehicle_is_offline() -> None:
    logic = DecisionLogic(limits=LIMITS)
    already = logic.request_mode(FlightMode.IDLE)
    assert already.accepted and already.reason == "already in IDLE"
    refused = logic.request_mode(FlightMode.TAKEOFF)
    assert not refused.accepted and refused.reason == "no load state received yet"
    logic.update_state(state((0.0, 0.0, 4.0)))
    assert logic.update_link(frozenset({3, 1}), 0.0) is None  # on the ground: nothing automatic
    refused = logic.request_mode(FlightMode.TAKEOFF)
    assert not refused.accepted and refused.reason == "vehicles [1, 3] offline: no TAKEOFF"
    assert logic.mode == FlightMode.IDLE
    logic.update_link(frozenset(), 1.0)
    assert logic.request_mode(FlightMode.TAKEOFF).accepted and logic.mode == FlightMode.TAKEOFF


def test_an_offline_vehicle_holds_then_lands_after_offline_hold_s() -> None:
    logic = flying()
    logic.update_state(state((0.5, 0.2, 1.0)))
    held = logic.update_link(frozenset({2}), 10.0)
    assert held.accepted and held.reason == "FLIGHT -> HOLD (automatic): vehicles [2] offline"
    assert logic.mode == FlightMode.HOLD
    np.testing.assert_array_equal(logic.reference().position_m, [0.5, 0.2, 1.0])
    refused = logic.request_mode(FlightMode.FLIGHT)
    assert not refused.accepted and refused.reason == "vehicles [2] offline: no FLIGHT"
    assert logic.update_link(frozenset({2}), 10.0 + LIMITS.offline_hold_s - 1e-6) is None
    landing = logic.update_link(frozenset({2}), 10.0 + LIMITS.offline_hold_s)
    assert landing.accepted and landing.reason.startswith("HOLD -> LANDING (automatic)")
    assert logic.mode == FlightMode.LANDING
    np.testing.assert_array_equal(logic.landing_position_m, [0.5, 0.2, 4.0])  # land here, at ground height


def test_the_offline_timer_restarts_when_the_vehicle_comes_back() -> None:
    logic = flying()
    logic.update_link(frozenset({2}), 0.0)
    assert logic.mode == FlightMode.HOLD
    assert logic.update_link(frozenset(), 1.5) is None and logic.offline_since_s is None
    assert logic.mode == FlightMode.HOLD, "back online leaves the mode to the operator"
    assert logic.update_link(frozenset({2}), 1.9) is None
    assert logic.update_link(frozenset({2}), 1.9 + LIMITS.offline_hold_s - 1e-6) is None
    assert logic.update_link(frozenset({2}), 1.9 + LIMITS.offline_hold_s).accepted


def test_sticks_inside_the_deadband_do_not_move_the_goal_and_full_stick_is_clipped() -> None:
    logic = flying()
    goal = logic.goal_position_m.copy()
    centred = logic.joystick((0.09, -0.09, 0.0, 0.05), 0.1)
    assert centred.accepted and centred.reason == "sticks centred"
    np.testing.assert_array_equal(logic.goal_position_m, goal)
    assert logic.joystick((3.0, 0.0, 0.0, 0.0), 0.1).accepted  # clipped to 1
    np.testing.assert_allclose(logic.goal_position_m, goal + [LIMITS.joystick_max_speed_m_s * 0.1, 0.0, 0.0])
    assert logic.joystick((0.0, 0.1, 0.0, 0.0), 0.1).accepted  # on the deadband: moves
    assert logic.goal_position_m[1] == pytest.approx(0.1 * LIMITS.joystick_max_speed_m_s * 0.1)
    for bad_dt in (0.0, -0.1, math.nan):
        assert not logic.joystick((1.0, 0.0, 0.0, 0.0), bad_dt).accepted


def test_every_refusal_is_false_with_its_exact_reason() -> None:
    """Outcomes compare whole: ``accepted is False`` (not merely falsy) and the reason the operator reads."""
    from mavts_controller.decision import Outcome

    logic = DecisionLogic(limits=LIMITS)
    assert logic.reference() is None
    assert logic.request_mode(9) == Outcome(
        False, "unknown mode 9; known: 0=IDLE, 1=TAKEOFF, 2=FLIGHT, 3=HOLD, 4=LANDING")
    assert logic.request_mode(FlightMode.FLIGHT) == Outcome(
        False, "IDLE -> FLIGHT is not allowed (from IDLE: TAKEOFF)")
    assert logic.request_mode(FlightMode.TAKEOFF) == Outcome(False, "no load state received yet")
    assert logic.joystick((0.5, 0.0, 0.0, 0.0), 0.1) == Outcome(
        False, "the joystick moves the goal only in FLIGHT with a goal set")
    assert logic.joystick((0.5, 0.0, math.nan, 0.0), 0.1) == Outcome(
        False, "joystick axes must be 4 finite numbers, got [0.5, 0.0, nan, 0.0]")
    assert logic.joystick((0.5, 0.0, 0.0), 0.1).accepted is False
    assert logic.joystick((0.5, 0.0, 0.0, 0.0), 0.0) == Outcome(False, "joystick dt_s must be > 0, got 0.0")
    bad = logic.set_goal((0.0, 0.0, 0.0), np.full((3, 3), math.nan))
    assert bad.accepted is False and bad.reason.startswith("goal orientation is not a rotation: ")
    far = logic.set_goal((9.0, 0.0, 0.0), GOAL_R)
    assert far == Outcome(False, goal_violation((9.0, 0.0, 0.0), GOAL_R, LIMITS))
    assert logic.goal_position_m is None and logic.goal_sequence == 0
    assert logic.set_goal((1.0, 0.0, 0.0), GOAL_R) == Outcome(True, "goal 1 accepted")
    assert logic.set_goal((1.0, 1.0, 0.0), GOAL_R) == Outcome(True, "goal 2 accepted")
    assert logic.goal_sequence == 2

    logic = DecisionLogic(limits=LIMITS)
    logic.update_state(state((0.0, 0.0, 4.0)))
    logic.request_mode(FlightMode.TAKEOFF)
    logic.update_state(state((0.0, 0.0, 2.0)))
    assert logic.mode == FlightMode.HOLD
    assert logic.request_mode(FlightMode.FLIGHT) == Outcome(
        False, "no goal set: send a goal_pose before switching to FLIGHT")
    assert logic.request_mode(FlightMode.LANDING) == Outcome(True, "HOLD -> LANDING")
    assert logic.request_mode(FlightMode.TAKEOFF) == Outcome(False, "LANDING -> TAKEOFF is not allowed "
                                                                    "(from LANDING: HOLD)")


def test_the_flight_reference_is_the_goal_and_a_quaternion_is_normalised() -> None:
    logic = flying()
    ref = logic.reference()
    np.testing.assert_array_equal(ref.position_m, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(ref.rotation, GOAL_R, atol=1e-12)
    assert ref.mode == "flight"
    q = np.array([0.9, 0.1, -0.3, 0.2])
    q_long = q / np.linalg.norm(q) * (1.0 + 0.5 * QUATERNION_NORM_TOLERANCE)
    R = rotation_from_goal_quaternion(q_long)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert goal_violation((0.0, 0.0), GOAL_R, LIMITS) == "goal position must be 3 finite numbers [m], got [0.0, 0.0]"


@pytest.mark.parametrize("on_bound", [True, False])
def test_pose_reached_and_landed_include_their_tolerances(on_bound: bool) -> None:
    """TAKEOFF ends at exactly the position, attitude and speed tolerances; LANDING at the height and speed."""
    tol, speed = LIMITS.position_tolerance_m, LIMITS.landed_speed_m_s
    nudge = 0.0 if on_bound else 1e-6
    logic = DecisionLogic(limits=LIMITS)
    logic.update_state(state((0.0, 0.0, 4.0)))
    logic.request_mode(FlightMode.TAKEOFF)
    target_z = 4.0 - LIMITS.takeoff_height_m
    moving = LoadState((0.0, 0.0, target_z + tol + nudge), GOAL_R, (0.0, speed + nudge, 0.0), (0.0, 0.0, 0.0))
    logic.update_state(moving)
    assert (logic.mode == FlightMode.HOLD) is on_bound
    logic = DecisionLogic(limits=LIMITS)
    logic.update_state(state((0.0, 0.0, 4.0)))
    logic.request_mode(FlightMode.TAKEOFF)
    logic.request_mode(FlightMode.LANDING)
    touching = LoadState((0.7, 0.0, 4.0 - tol - nudge), GOAL_R, (speed + nudge, 0.0, 0.0), (0.0, 0.0, 0.0))
    logic.update_state(touching)
    assert (logic.mode == FlightMode.IDLE) is on_bound


def test_integer_input_becomes_a_float_goal() -> None:
    """A goal given in whole metres is stored and published as floats (the joystick adds fractions to it)."""
    logic = flying()
    assert logic.set_goal((1, -2, 0), GOAL_R).accepted
    assert logic.goal_position_m.dtype == np.float64 and logic.goal_rotation.dtype == np.float64
    assert logic.joystick((1, 0, 0, 0), 0.5).accepted
    np.testing.assert_allclose(logic.goal_position_m, [1.0 + 0.5 * LIMITS.joystick_max_speed_m_s, -2.0, 0.0])


# ---------------------------------------------------------------- exact bounds, exact reasons

EXACT = dataclasses.replace(LIMITS, position_tolerance_m=0.0, attitude_tolerance_rad=0.0, landed_speed_m_s=0.0)
"""Zero tolerances: only the exact pose (identity attitude, bit-exact heights) counts as reached."""


def still(position_m: tuple[float, float, float], rotation: np.ndarray = np.eye(3)) -> LoadState:
    return LoadState(position_m=position_m, rotation=rotation, velocity_m_s=(0.0, 0.0, 0.0),
                     angular_velocity_rad_s=(0.0, 0.0, 0.0))


def test_with_zero_tolerances_the_exact_take_off_pose_and_ground_height_still_count() -> None:
    """Pose reached and landed are ``error <= tolerance``: a zero error meets a zero tolerance."""
    logic = DecisionLogic(limits=EXACT)
    logic.update_state(still((0.0, 0.0, 4.0)))  # ground at z = 4 m, identity attitude
    assert logic.request_mode(FlightMode.TAKEOFF).accepted
    logic.update_state(still((0.0, 0.0, 2.0)))  # exactly takeoff_height_m = 2 m up, same attitude, at rest
    assert logic.mode == FlightMode.HOLD
    assert logic.request_mode(FlightMode.LANDING).accepted
    logic.update_state(still((0.5, 0.0, 4.0)))  # exactly ground height (off the landing point: allowed)
    assert logic.mode == FlightMode.IDLE


def test_a_take_off_pose_missed_by_exactly_the_tolerance_is_reached() -> None:
    """Tolerances of 0.25 m (exact in binary): a position error of exactly 0.25 m ends TAKEOFF and LANDING."""
    quarter = dataclasses.replace(LIMITS, position_tolerance_m=0.25)
    logic = DecisionLogic(limits=quarter)
    logic.update_state(still((0.0, 0.0, 4.0)))
    logic.request_mode(FlightMode.TAKEOFF)
    logic.update_state(still((0.0, 0.0, 2.25)))
    assert logic.mode == FlightMode.HOLD
    logic.request_mode(FlightMode.LANDING)
    logic.update_state(still((0.0, 0.0, 3.75)))
    assert logic.mode == FlightMode.IDLE


def test_an_attitude_error_equal_to_the_tolerance_ends_take_off() -> None:
    """||log(R_ground^T R)|| equal to attitude_tolerance_rad counts as reached; a tolerance just under it does not."""
    from mavts_controller.so3 import exp_so3, log_so3

    tilted = exp_so3([0.0, 0.0, 0.04])
    error_rad = float(np.linalg.norm(log_so3(np.eye(3).T @ tilted)))
    assert error_rad == pytest.approx(0.04, rel=1e-12)
    for tolerance, reached in ((error_rad, True), (math.nextafter(error_rad, 0.0), False)):
        logic = DecisionLogic(limits=dataclasses.replace(LIMITS, attitude_tolerance_rad=tolerance))
        logic.update_state(still((0.0, 0.0, 4.0)))
        logic.request_mode(FlightMode.TAKEOFF)
        logic.update_state(still((0.0, 0.0, 2.0), tilted))
        assert (logic.mode == FlightMode.HOLD) is reached


def test_the_refused_transition_lists_every_allowed_one() -> None:
    """From FLIGHT the operator may ask for HOLD or LANDING: the reason names both, comma-separated."""
    from mavts_controller.decision import Outcome

    logic = flying()
    assert logic.request_mode(FlightMode.TAKEOFF) == Outcome(
        False, "FLIGHT -> TAKEOFF is not allowed (from FLIGHT: HOLD, LANDING)")
    assert logic.request_mode(FlightMode.IDLE) == Outcome(
        False, "FLIGHT -> IDLE is not allowed (from FLIGHT: HOLD, LANDING)")


def test_an_offline_refusal_is_false_and_the_automatic_landing_names_the_time_offline() -> None:
    from mavts_controller.decision import Outcome

    logic = flying()
    logic.update_state(state((0.5, 0.2, 1.0)))
    logic.update_link(frozenset({2, 4}), 10.0)
    assert logic.request_mode(FlightMode.FLIGHT) == Outcome(False, "vehicles [2, 4] offline: no FLIGHT")
    landing = logic.update_link(frozenset({2, 4}), 12.5)  # offline since 10.0 s: 2.5 s later
    assert landing == Outcome(True, "HOLD -> LANDING (automatic): vehicles [2, 4] offline for 2.50 s")


def test_the_joystick_moves_the_goal_only_in_flight() -> None:
    """In HOLD with a goal set, the sticks are refused and the goal stays where it was."""
    from mavts_controller.decision import Outcome

    logic = flying()
    assert logic.request_mode(FlightMode.HOLD).accepted
    goal, rotation = logic.goal_position_m.copy(), logic.goal_rotation.copy()
    assert logic.joystick((1.0, 0.0, 0.0, 1.0), 0.1) == Outcome(
        False, "the joystick moves the goal only in FLIGHT with a goal set")
    np.testing.assert_array_equal(logic.goal_position_m, goal)
    np.testing.assert_array_equal(logic.goal_rotation, rotation)


def test_the_joystick_needs_both_halves_of_the_goal() -> None:
    """A logic given a goal position without its attitude (fields set directly) refuses to move it."""
    from mavts_controller.decision import Outcome

    logic = DecisionLogic(limits=LIMITS, mode=FlightMode.FLIGHT, goal_position_m=np.array([1.0, 0.0, 0.0]))
    assert logic.joystick((1.0, 0.0, 0.0, 0.0), 0.1) == Outcome(
        False, "the joystick moves the goal only in FLIGHT with a goal set")
    np.testing.assert_array_equal(logic.goal_position_m, [1.0, 0.0, 0.0])


def test_full_negative_stick_is_clipped_to_minus_one() -> None:
    """Stick -3 moves the goal like stick -1: -joystick_max_speed_m_s * dt_s along that axis [m; {E}]."""
    logic = flying()
    goal = logic.goal_position_m.copy()
    assert logic.joystick((-3.0, 0.0, 0.0, 0.0), 0.1).accepted
    np.testing.assert_allclose(logic.goal_position_m, goal - [LIMITS.joystick_max_speed_m_s * 0.1, 0.0, 0.0],
                               atol=1e-15)
    assert logic.joystick((0.0, -1.5, 0.0, 0.0), 0.2).accepted
    np.testing.assert_allclose(logic.goal_position_m, goal - [LIMITS.joystick_max_speed_m_s * 0.1,
                                                              LIMITS.joystick_max_speed_m_s * 0.2, 0.0], atol=1e-15)


def test_the_yaw_stick_turns_the_goal_by_rate_times_dt() -> None:
    """Yaw stick 1 for dt = 0.1 s turns the goal by 0.05 rad about the world z axis (rate 0.5 rad/s)."""
    from mavts_controller.so3 import exp_so3

    logic = flying()
    rotation = logic.goal_rotation.copy()
    assert logic.joystick((0.0, 0.0, 0.0, 1.0), 0.1).accepted
    angle = LIMITS.joystick_max_yaw_rate_rad_s * 0.1
    np.testing.assert_allclose(logic.goal_rotation, exp_so3([0.0, 0.0, angle]) @ rotation, atol=1e-12)
    assert logic.joystick((0.0, 0.0, 0.0, -3.0), 0.1).accepted  # clipped to -1: turns back
    np.testing.assert_allclose(logic.goal_rotation, rotation, atol=1e-12)


def test_no_reference_before_a_state_even_with_a_configured_ground_pose() -> None:
    """A ground pose given up front (as the fault runs do) is not a measured state: no reference yet."""
    logic = DecisionLogic(limits=LIMITS, ground_position_m=np.array([0.0, 0.0, 4.0]), ground_rotation=GOAL_R)
    assert logic.reference() is None
    logic.update_state(state((0.0, 0.0, 3.0)))
    np.testing.assert_array_equal(logic.reference().position_m, [0.0, 0.0, 4.0])  # the configured ground, not z = 3


def test_a_logic_started_in_landing_descends_to_the_ground_pose() -> None:
    """LANDING without a "land here" request (mode given at construction) lands at the ground pose."""
    logic = DecisionLogic(limits=LIMITS, mode=FlightMode.LANDING, ground_position_m=np.array([1.0, 2.0, 4.0]),
                          ground_rotation=GOAL_R)
    logic.update_state(state((0.0, 0.0, 3.8)))
    ref = logic.reference()
    np.testing.assert_array_equal(ref.position_m, [1.0, 2.0, 4.0])  # 0.2 m below: within the vertical lead
    np.testing.assert_array_equal(ref.rotation, GOAL_R)
    assert ref.mode == "landing"


def test_a_level_goal_with_round_off_above_one_is_reported_as_zero_tilt() -> None:
    """e3'Re3 = 1 + 2 ulp (a level rotation after round-off) is outside the band and reads 0.0 deg, no domain error."""
    R = np.eye(3)
    R[2, 2] = 1.0 + 2.0 * np.finfo(float).eps
    reason = goal_violation((0.0, 0.0, 0.0), R, LIMITS)
    assert reason == "goal attitude tilt e3'Re3 = 1.0000 is outside the tilt band [0.8, 0.85] (tilt 0.0 deg)"

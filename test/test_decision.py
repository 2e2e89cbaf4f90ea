"""Decision logic: mode machine, goal validation, joystick (ROS-free)."""
from __future__ import annotations

import numpy as np
import pytest
from mavts_controller.decision import (ALLOWED_REQUESTS, DecisionLimits, DecisionLogic, FlightMode, Obstacle,
                                       goal_violation, rotation_from_goal_quaternion)
from mavts_controller.so3 import exp_so3, quaternion_from_rotation
from mavts_controller.state import LOAD_REFERENCE_MODES, LoadState
from mavts_swarmlink import protocol
from support.paper import PAPER_GOAL_ROTATION

LIMITS = DecisionLimits(obstacles=(Obstacle(center_m=(1.0, 0.0, 5.0), radius_m=1.5),), obstacle_margin_m=0.3)


def state_at(position_m: tuple[float, float, float], rotation: np.ndarray = PAPER_GOAL_ROTATION,
             speed_m_s: float = 0.0) -> LoadState:
    return LoadState(position_m=position_m, rotation=rotation, velocity_m_s=(speed_m_s, 0.0, 0.0),
                     angular_velocity_rad_s=(0.0, 0.0, 0.0))


def flying_logic() -> DecisionLogic:
    logic = DecisionLogic(limits=LIMITS)
    logic.update_state(state_at((0.0, 0.0, 10.0)))
    assert logic.request_mode(FlightMode.TAKEOFF).accepted
    logic.update_state(state_at((0.0, 0.0, 8.0)))  # take-off pose reached, no goal yet
    assert logic.mode == FlightMode.HOLD
    assert logic.set_goal((0.0, 0.0, 0.0), PAPER_GOAL_ROTATION).accepted
    assert logic.request_mode(FlightMode.FLIGHT).accepted
    return logic


def test_paper_goal_is_admissible_and_tilted_goal_is_not() -> None:
    assert goal_violation((0.0, 0.0, 0.0), PAPER_GOAL_ROTATION, LIMITS) is None
    level = np.eye(3)
    reason = goal_violation((0.0, 0.0, 0.0), level, LIMITS)
    assert reason is not None and "tilt band" in reason and "[0.8, 0.85]" in reason


@pytest.mark.parametrize("position, words", [
    ((1.0, 0.0, 5.5), "obstacles[0]"),
    ((0.0, 99.0, 0.0), "workspace"),
    ((float("nan"), 0.0, 0.0), "finite"),
])
def test_inadmissible_goal_positions_are_refused_with_reason(position: tuple[float, ...], words: str) -> None:
    logic = flying_logic()
    before = logic.goal_position_m.copy()
    outcome = logic.set_goal(position, PAPER_GOAL_ROTATION)
    assert not outcome.accepted and words in outcome.reason
    np.testing.assert_array_equal(logic.goal_position_m, before)  # last valid goal kept


@pytest.mark.parametrize("quaternion, words", [
    ((1.0, 0.0, 0.0, 0.5), "unit quaternion"),
    ((float("inf"), 0.0, 0.0, 0.0), "finite"),
    ((0.0, 0.0, 0.0), "4 finite"),
])
def test_malformed_goal_quaternions_are_refused(quaternion: tuple[float, ...], words: str) -> None:
    with pytest.raises(ValueError, match=words):
        rotation_from_goal_quaternion(quaternion)


def test_goal_quaternion_round_trips() -> None:
    q = quaternion_from_rotation(PAPER_GOAL_ROTATION)
    np.testing.assert_allclose(rotation_from_goal_quaternion(q), PAPER_GOAL_ROTATION, atol=1e-12)


def test_pilot_transitions_and_automatic_ends() -> None:
    logic = DecisionLogic(limits=LIMITS)
    assert not logic.request_mode(FlightMode.TAKEOFF).accepted  # no state yet
    logic.update_state(state_at((0.0, 0.0, 10.0)))
    assert logic.reference().mode == "idle"
    refused = logic.request_mode(FlightMode.FLIGHT)
    assert not refused.accepted and "IDLE -> FLIGHT is not allowed" in refused.reason
    assert logic.request_mode(FlightMode.TAKEOFF).accepted
    # The take-off pose is 2 m up (z down); the reference leads the measured height by 0.5 m.
    np.testing.assert_allclose(logic.reference().position_m, (0.0, 0.0, 9.5))
    logic.update_state(state_at((0.0, 0.0, 9.0)))
    assert logic.mode == FlightMode.TAKEOFF  # not there yet
    assert logic.set_goal((0.0, 0.0, 0.0), PAPER_GOAL_ROTATION).accepted
    logic.update_state(state_at((0.0, 0.0, 8.05)))
    assert logic.mode == FlightMode.FLIGHT  # take-off ends by itself, goal known
    assert logic.request_mode(FlightMode.HOLD).accepted
    np.testing.assert_allclose(logic.reference().position_m, (0.0, 0.0, 8.05))
    assert not logic.request_mode(FlightMode.IDLE).accepted  # never disarm in the air
    assert logic.request_mode(FlightMode.LANDING).accepted
    logic.update_state(state_at((0.0, 0.0, 10.0), speed_m_s=0.5))
    assert logic.mode == FlightMode.LANDING  # still moving
    logic.update_state(state_at((0.0, 0.0, 10.0)))
    assert logic.mode == FlightMode.IDLE


def test_unknown_mode_is_refused_with_the_known_ones() -> None:
    logic = flying_logic()
    outcome = logic.request_mode(17)
    assert not outcome.accepted and "unknown mode 17" in outcome.reason and "4=LANDING" in outcome.reason
    assert logic.mode == FlightMode.FLIGHT


def test_every_disallowed_transition_is_refused() -> None:
    for start in FlightMode:
        for target in FlightMode:
            if target == start or target in ALLOWED_REQUESTS[start]:
                continue
            logic = DecisionLogic(limits=LIMITS, mode=start)
            logic.update_state(state_at((0.0, 0.0, 10.0)))
            logic.mode = start
            assert not logic.request_mode(target).accepted, (start, target)
            assert logic.mode == start


def test_joystick_moves_goal_at_bounded_speed_and_keeps_tilt() -> None:
    logic = flying_logic()
    tilt_before = logic.goal_rotation[2, 2]
    for _ in range(10):
        assert logic.joystick((1.0, 0.0, 0.0, 1.0), dt_s=0.1).accepted
    np.testing.assert_allclose(logic.goal_position_m, (LIMITS.joystick_max_speed_m_s * 1.0, 0.0, 0.0), atol=1e-12)
    assert logic.goal_rotation[2, 2] == pytest.approx(tilt_before, abs=1e-12)


def test_joystick_cannot_push_goal_into_obstacle() -> None:
    logic = flying_logic()
    assert logic.set_goal((1.0, 0.0, 2.95), PAPER_GOAL_ROTATION).accepted  # 0.55 m from the surface
    for _ in range(50):
        logic.joystick((0.0, 0.0, 1.0, 0.0), dt_s=0.1)  # push down (+z) toward the obstacle
    clearance = np.linalg.norm(logic.goal_position_m - np.array((1.0, 0.0, 5.0))) - 1.5
    assert clearance >= LIMITS.obstacle_margin_m


def test_limits_reject_inconsistent_configuration() -> None:
    with pytest.raises(ValueError, match="tilt_cos_band"):
        DecisionLimits(tilt_cos_band=(0.9, 0.8))
    with pytest.raises(ValueError, match="workspace_min_m"):
        DecisionLimits(workspace_min_m=(0.0, 0.0, 0.0), workspace_max_m=(1.0, -1.0, 1.0))
    with pytest.raises(ValueError, match="radius_m"):
        DecisionLimits(obstacles=(Obstacle(center_m=(0.0, 0.0, 0.0), radius_m=-1.0),))


def test_landing_ends_on_the_ground_even_off_the_landing_pose() -> None:
    """A landing detector: ground height and at rest; a small offset or tilt does not keep it flying."""
    logic = flying_logic()
    assert logic.request_mode(FlightMode.LANDING).accepted
    tilted = exp_so3(np.array([0.15, 0.0, 0.0])) @ PAPER_GOAL_ROTATION
    logic.update_state(state_at((0.4, -0.3, 10.0), rotation=tilted, speed_m_s=0.3))
    assert logic.mode == FlightMode.LANDING      # still moving
    logic.update_state(state_at((0.4, -0.3, 9.5), rotation=tilted))
    assert logic.mode == FlightMode.LANDING      # at rest but 0.5 m above the ground
    logic.update_state(state_at((0.4, -0.3, 10.0), rotation=tilted))
    assert logic.mode == FlightMode.IDLE


def test_takeoff_and_landing_references_lead_by_a_bounded_height() -> None:
    logic = DecisionLogic(limits=LIMITS)
    logic.update_state(state_at((1.0, 2.0, 10.0)))
    assert logic.request_mode(FlightMode.TAKEOFF).accepted
    for z in (10.0, 9.7, 8.4):
        logic.update_state(state_at((1.0, 2.0, z), speed_m_s=0.4))
        assert logic.reference().position_m[2] == pytest.approx(max(8.0, z - LIMITS.vertical_lead_m))
    logic.update_state(state_at((1.0, 2.0, 8.0)))
    assert logic.mode == FlightMode.HOLD
    assert logic.set_goal((3.0, 0.0, 2.0), PAPER_GOAL_ROTATION).accepted
    assert logic.request_mode(FlightMode.FLIGHT).accepted
    logic.update_state(state_at((3.0, 0.0, 2.0)))
    assert logic.request_mode(FlightMode.LANDING).accepted
    reference = logic.reference()
    np.testing.assert_allclose(reference.position_m, (3.0, 0.0, 2.5))  # down where it is, 0.5 m lead


def test_flight_modes_name_each_reference_mode_and_match_the_wire_enum() -> None:
    """The decision core and Swarmlink each define the modes (neither imports the other): they must agree."""
    assert tuple(mode.reference_mode for mode in FlightMode) == LOAD_REFERENCE_MODES
    assert [(m.name, int(m)) for m in FlightMode] == [(m.name, int(m)) for m in protocol.FlightMode]
    assert FlightMode(2) is FlightMode.FLIGHT and FlightMode.FLIGHT.reference_mode == "flight"

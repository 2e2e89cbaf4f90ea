"""Allocation where the main tests do not look: per-vehicle thrust limits, the cache of the module function,
per-vehicle headings, a thrust axis along the heading, and the mixed zero/non-zero thrust case.

Each expectation is derived here from the definitions (the pseudo-inverse of the active vehicles' B, the
cone and ball of U_T, the axes of (45)-(46)), not from the allocator's own intermediate results.
"""
import math

import numpy as np
import pytest
from mavts_controller.airframe import build_system_model
from mavts_controller.allocation import (MIN_THRUST_FOR_DIRECTION_N, AllocationResult, Allocator, allocate,
                                         vehicle_commands)
from mavts_controller.so3 import exp_so3


def hover(model, share: float = 1.0) -> np.ndarray:
    """The wrench u = (F, tau) that holds ``share`` of the load's weight, level, without torque."""
    return np.concatenate([[0.0, 0.0, -share * model.weight_N], np.zeros(3)])


def in_U_T(Y: np.ndarray, limits_N: np.ndarray, cos_min: float, tol: float = 1e-9) -> bool:
    """Every Y_i in the ball of its own limit and in the cone angle(Y_i, -e3) <= acos(cos_min)."""
    norm = np.linalg.norm(Y, axis=1)
    return bool(np.all(norm <= limits_N + tol) and np.all(cos_min * norm + Y[:, 2] <= tol))


def test_a_failed_vehicle_gets_no_thrust_and_no_share_of_the_minimum_norm_solution(paper_airframe, paper_model):
    T_m = paper_airframe.vehicle.max_thrust_N
    limits = np.array([T_m] * 5 + [0.0])
    allocator = Allocator(paper_model, paper_airframe, thrust_limits_N=limits)
    np.testing.assert_array_equal(allocator.thrust_limits_N, limits)
    u = hover(paper_model, 0.5)
    result = allocator.allocate(u[:3], u[3:])
    # the pseudo-inverse of the five vehicles that can thrust, the failed one's columns left out
    expected = np.zeros(18)
    expected[:15] = np.linalg.pinv(np.asarray(paper_model.B)[:, :15]) @ u
    assert result.method == "min_norm" and result.feasible and result.iterations == 0
    np.testing.assert_allclose(result.thrust_vectors_N.ravel(), expected, atol=1e-9)
    np.testing.assert_allclose(paper_model.B @ result.thrust_vectors_N.ravel(), u, atol=1e-9)
    np.testing.assert_allclose(result.achieved_wrench, u, atol=1e-9)
    np.testing.assert_allclose(result.residual, np.zeros(6), atol=1e-9)


def test_a_small_positive_limit_still_takes_its_share(paper_airframe, paper_model):
    """A vehicle limited to 1.5 N is not a failed one: with a light demand it carries its equal share."""
    T_m = paper_airframe.vehicle.max_thrust_N
    limits = np.array([T_m] * 5 + [1.5])
    allocator = Allocator(paper_model, paper_airframe, thrust_limits_N=limits)
    u = np.array([0.0, 0.0, -6.0, 0.0, 0.0, 0.0])  # 1 N a vehicle
    result = allocator.allocate(u[:3], u[3:])
    assert result.method == "min_norm"
    np.testing.assert_allclose(result.thrust_vectors_N.ravel(), np.linalg.pinv(paper_model.B) @ u, atol=1e-9)


def test_reduced_limits_bound_every_vehicle_and_the_demand_is_met(paper_airframe, paper_model):
    """All limits at 60 % and demands the minimum-norm point often cannot meet inside them: the result is
    inside each vehicle's own ball and the tilt cone, and exact when reported feasible."""
    T_m = paper_airframe.vehicle.max_thrust_N
    limits = np.array([0.6 * T_m] * 6)
    allocator = Allocator(paper_model, paper_airframe, thrust_limits_N=limits)
    rng = np.random.default_rng(7)
    newton = 0
    for _ in range(40):
        u = hover(paper_model, rng.uniform(0.5, 0.9))
        u[:2] = rng.normal(size=2) * 0.5 * paper_model.weight_N
        u[3:] = rng.normal(size=3) * 3.0
        result = allocator.allocate(u[:3], u[3:])
        assert in_U_T(result.thrust_vectors_N, limits, paper_airframe.joint_cos_min)
        assert result.method in ("min_norm", "newton", "projected_Uw", "closest"), result.method
        assert isinstance(result.iterations, int) and (result.iterations == 0) == (result.method == "min_norm")
        np.testing.assert_allclose(result.residual, result.achieved_wrench - u, atol=1e-12)
        if result.feasible:
            np.testing.assert_allclose(paper_model.B @ result.thrust_vectors_N.ravel(), u, atol=1e-6)
        newton += result.method == "newton"
    assert newton >= 5, "the demands must reach the Newton path"


def test_large_lateral_demands_stay_inside_the_tilt_cone(paper_airframe, paper_model):
    allocator = Allocator(paper_model, paper_airframe)
    limits = np.full(6, paper_airframe.vehicle.max_thrust_N)
    W = paper_model.weight_N
    for lateral in (0.3, 0.6, 0.9, 1.2):
        u = np.array([lateral * W, -0.5 * lateral * W, -W, 0.0, 0.0, 0.0])
        result = allocator.allocate(u[:3], u[3:])
        assert in_U_T(result.thrust_vectors_N, limits, paper_airframe.joint_cos_min), lateral


def test_the_module_function_keeps_one_allocator_per_system(paper_airframe, paper_model, prototype_airframe):
    prototype_model = build_system_model(prototype_airframe)
    for model, airframe in ((paper_model, paper_airframe), (prototype_model, prototype_airframe),
                            (paper_model, paper_airframe)):
        u = hover(model, 0.9)
        result = allocate(u[:3], u[3:], model, airframe)
        assert result.thrust_vectors_N.shape == (airframe.n, 3)
        np.testing.assert_allclose(model.B @ result.thrust_vectors_N.ravel(), u, atol=1e-7)


def test_a_given_wrench_set_is_the_one_used(paper_airframe, paper_model):
    from mavts_controller.wrench_set import admissible_wrench_set

    ws = admissible_wrench_set(paper_model, paper_airframe)
    allocator = Allocator(paper_model, paper_airframe, wrench_set=ws)
    assert allocator.wrench_set is ws
    result = allocator.allocate([0.0, 0.0, -500.0], [0.0, 0.0, 30.0])  # unreachable: projected onto U_w
    assert allocator.wrench_set is ws and result.method == "projected_Uw"


def level_result(n: int, thrust_N: float = 10.0) -> AllocationResult:
    Y = np.tile([0.0, 0.0, -thrust_N], (n, 1))
    return AllocationResult(Y, True, np.zeros(6), "min_norm", 0, np.zeros(6))


def test_one_heading_per_vehicle():
    yaws = [0.0, 0.4, -1.1, 2.9]
    for command, yaw in zip(vehicle_commands(level_result(4), np.eye(3), yaws), yaws):
        np.testing.assert_allclose(command.rotation_cmd[:, 0], [math.cos(yaw), math.sin(yaw), 0.0], atol=1e-12)
        np.testing.assert_allclose(command.rotation_cmd[:, 2], [0.0, 0.0, 1.0], atol=1e-12)


def test_a_thrust_axis_along_the_heading_takes_the_load_x_axis():
    """b3 parallel to c = (cos psi, sin psi, 0): b2 = b3 x (R0 e1) instead, the others as usual."""
    R0 = exp_so3([0.0, 0.0, 0.5 * math.pi])  # the load's x axis is world y
    b3_world = np.array([1.0, 0.0, 0.0])  # along the heading psi = 0
    Y = np.array([-(R0.T @ b3_world) * 4.0, [0.0, 0.0, -4.0]])
    result = AllocationResult(Y, True, np.zeros(6), "newton", 1, np.zeros(6))
    degenerate, level = vehicle_commands(result, R0, 0.0)
    np.testing.assert_allclose(degenerate.rotation_cmd[:, 2], b3_world, atol=1e-12)
    np.testing.assert_allclose(degenerate.rotation_cmd[:, 1], np.cross(b3_world, R0[:, 0]), atol=1e-12)
    R = degenerate.rotation_cmd
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    b3_level = -R0 @ Y[1] / 4.0
    b2_level = np.cross(b3_level, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(level.rotation_cmd[:, 1], b2_level / np.linalg.norm(b2_level), atol=1e-12)


def test_next_to_a_vehicle_without_thrust_the_others_point_their_thrust():
    R0 = exp_so3([0.1, -0.2, 0.3])
    Y = np.array([[0.0, 0.0, 0.0], [1.0, -2.0, -9.0], [0.5 * MIN_THRUST_FOR_DIRECTION_N, 0.0, 0.0]])
    result = AllocationResult(Y, True, np.zeros(6), "newton", 1, np.zeros(6))
    idle, lifting, weak = vehicle_commands(result, R0, 0.2)
    np.testing.assert_allclose(idle.rotation_cmd[:, 2], R0[:, 2], atol=1e-12)
    np.testing.assert_allclose(weak.rotation_cmd[:, 2], R0[:, 2], atol=1e-12)
    np.testing.assert_allclose(lifting.rotation_cmd[:, 2], -R0 @ Y[1] / np.linalg.norm(Y[1]), atol=1e-12)
    assert lifting.thrust_N == pytest.approx(np.linalg.norm(Y[1]))


def test_commands_are_read_only_and_the_rate_is_a_3_vector():
    for command in vehicle_commands(level_result(3), np.eye(3), 0.3):
        assert not command.rotation_cmd.flags.writeable and not command.body_rate_cmd_rad_s.flags.writeable
        assert command.body_rate_cmd_rad_s.shape == (3,)
        np.testing.assert_array_equal(command.body_rate_cmd_rad_s, np.zeros(3))


def test_an_unreachable_wrench_is_projected_onto_U_w_component_by_component(paper_airframe, paper_model):
    """U_w is a cylinder of forces (horizontal radius, vertical interval) times a ball of torques: the
    projection scales the horizontal force and the torque onto their radii and clips the vertical force."""
    allocator = Allocator(paper_model, paper_airframe)
    for u in (np.array([300.0, -200.0, -500.0, 10.0, -20.0, 30.0]), np.array([-40.0, 90.0, 80.0, 0.0, 0.0, -60.0])):
        result = allocator.allocate(u[:3], u[3:])
        ws = allocator.wrench_set
        expected = u.copy()
        expected[:2] *= min(1.0, ws.F_m_h_N / math.hypot(u[0], u[1]))
        expected[2] = min(max(u[2], -ws.F_z_centre_N - ws.F_m_z_N), -ws.F_z_centre_N + ws.F_m_z_N)
        expected[3:] *= min(1.0, ws.tau_m_Nm / np.linalg.norm(u[3:]))
        assert result.method == "projected_Uw" and not result.feasible
        np.testing.assert_allclose(result.achieved_wrench, expected, atol=1e-6)


def test_a_force_or_torque_of_the_wrong_length_is_refused(paper_airframe, paper_model):
    allocator = Allocator(paper_model, paper_airframe)
    for F, tau in (([0.0, -100.0], [0.0, 0.0, 0.0]), ([0.0, 0.0, -100.0], [0.0, 0.0])):
        with pytest.raises(ValueError):
            allocator.allocate(F, tau)


# ----------------------------------------------------------------------------- U_T violation, closed forms

def test_thrust_set_violation_is_the_larger_of_the_ball_and_the_cone_margin_N(paper_airframe):
    """max(|Y| - T_m, L_c |Y| + Y_z) over vehicles, by hand: Y = (1, 2, -3) N has |Y| = sqrt(14) N."""
    from mavts_controller.allocation import thrust_set_violation

    L_c, T_m = paper_airframe.joint_cos_min, paper_airframe.vehicle.max_thrust_N
    cone = L_c * math.sqrt(14.0) - 3.0  # tilted vehicle: inside the cone, the larger margin
    assert thrust_set_violation([[1.0, 2.0, -3.0], [0.0, 0.0, -5.0]], paper_airframe) == pytest.approx(cone, abs=1e-12)
    # a vertical vehicle above T_m: the ball decides, |Y| - T_m
    assert thrust_set_violation([[0.0, 0.0, -40.0]], paper_airframe) == pytest.approx(40.0 - T_m, abs=1e-12)
    # horizontal thrust: cone margin L_c |Y| > 0
    assert thrust_set_violation([[2.0, 0.0, 0.0]], paper_airframe) == pytest.approx(2.0 * L_c, abs=1e-12)


def test_thrust_set_violation_of_float32_or_integer_thrust_is_evaluated_in_double_precision(paper_airframe):
    """The value does not depend on the input's dtype: float32 (1, 2, -3) N is exact, so is its margin."""
    from mavts_controller.allocation import thrust_set_violation

    expected = paper_airframe.joint_cos_min * math.sqrt(14.0) - 3.0
    for Y in (np.array([[1.0, 2.0, -3.0]], dtype=np.float32), [[1, 2, -3]]):
        assert thrust_set_violation(Y, paper_airframe) == pytest.approx(expected, abs=1e-13)


# ----------------------------------------------------------------------------- headings (46)

def test_a_float32_yaw_is_read_at_double_precision():
    """psi given as float32 (one for all, or one per vehicle): b1 = (cos psi, sin psi, 0) with psi = float(psi32)
    to 1e-13, not cos/sin evaluated in float32 (about 3e-8 off)."""
    yaw32 = np.float32(0.3)
    psi = float(yaw32)
    for yaw in (yaw32, np.array([yaw32, yaw32], dtype=np.float32)):
        for command in vehicle_commands(level_result(2), np.eye(3), yaw):
            np.testing.assert_allclose(command.rotation_cmd[:, 0], [math.cos(psi), math.sin(psi), 0.0], rtol=0, atol=1e-13)


def test_thrust_axes_along_their_own_headings_take_the_load_x_axis_each():
    """Two vehicles, each b3 along its own heading c_i: then b1_i is the part of R0 e1 normal to b3_i, normalised
    (b2_i = b3_i x R0 e1 / |b3_i x R0 e1|), for each vehicle with its own norm."""
    R0 = exp_so3([0.3, -0.5, 0.9])
    yaws = [0.2, 1.3]
    b3s = [np.array([math.cos(y), math.sin(y), 0.0]) for y in yaws]
    Y = np.array([-(R0.T @ b3) * T for b3, T in zip(b3s, (3.0, 7.0))])
    result = AllocationResult(Y, True, np.zeros(6), "newton", 1, np.zeros(6))
    x0 = R0[:, 0]
    norms = []
    for command, b3 in zip(vehicle_commands(result, R0, yaws), b3s):
        R = command.rotation_cmd
        b1 = x0 - (x0 @ b3) * b3
        norms.append(np.linalg.norm(b1))
        np.testing.assert_allclose(R[:, 2], b3, atol=1e-12)
        np.testing.assert_allclose(R[:, 0], b1 / np.linalg.norm(b1), atol=1e-12)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert abs(norms[0] - norms[1]) > 0.1  # the two normalisations differ


def test_the_load_x_axis_fallback_is_strictly_below_1e_9():
    """|b3 x c| = 1e-9 exactly still gives b2 = (b3 x c)/|b3 x c|; only a smaller one (here 0) takes R0 e1.

    Exact arithmetic: R0 the quarter turn about z (R0 e1 = e2), psi = 0 (c = e1), b3 = (1, 0, 1e-9) with |Y| = 1.
    """
    R0 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    Y = np.array([[0.0, 2.0, 0.0],  # b3 = e1 = c: |b3 x c| = 0, the fallback
                  [0.0, 1.0, -1e-9]])  # b3 = (1, 0, 1e-9): b3 x c = (0, 1e-9, 0)
    result = AllocationResult(Y, True, np.zeros(6), "newton", 1, np.zeros(6))
    along, at_threshold = vehicle_commands(result, R0, 0.0)
    np.testing.assert_allclose(along.rotation_cmd[:, 1], [0.0, 0.0, 1.0], atol=1e-15)  # e1 x e2
    np.testing.assert_allclose(at_threshold.rotation_cmd[:, 2], [1.0, 0.0, 1e-9], rtol=0, atol=1e-18)
    np.testing.assert_array_equal(at_threshold.rotation_cmd[:, 1], [0.0, 1.0, 0.0])


def test_a_thrust_of_exactly_the_direction_threshold_keeps_the_home_attitude():
    """T_i = MIN_THRUST_FOR_DIRECTION_N (1e-6 N, exact for Y = (1e-6, 0, 0)) counts as no thrust to point:
    b3 = R0 e3, while the lifting vehicle next to it points -R0 Y / T."""
    R0 = exp_so3([0.2, 0.1, -0.4])
    Y = np.array([[MIN_THRUST_FOR_DIRECTION_N, 0.0, 0.0], [1.0, 2.0, -9.0]])
    result = AllocationResult(Y, True, np.zeros(6), "newton", 1, np.zeros(6))
    idle, lifting = vehicle_commands(result, R0, 0.1)
    assert idle.thrust_N == MIN_THRUST_FOR_DIRECTION_N
    np.testing.assert_allclose(idle.rotation_cmd[:, 2], R0[:, 2], atol=1e-12)
    np.testing.assert_allclose(lifting.rotation_cmd[:, 2], -R0 @ Y[1] / np.linalg.norm(Y[1]), atol=1e-12)

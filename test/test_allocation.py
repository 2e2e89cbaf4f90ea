"""Allocation to U_T and the commands (45)-(46)."""
import math

import numpy as np
import pytest
from mavts_controller.allocation import Allocator, allocate, thrust_set_violation, vehicle_commands
from mavts_controller.so3 import exp_so3, log_so3

SEED = 41


@pytest.fixture
def six(paper_airframe, paper_model):
    # built for each test (0.1 ms): the mutation run credits a constructor only to the tests that call it
    return paper_airframe, paper_model, Allocator(paper_model, paper_airframe)


def test_min_norm_path_is_exact_and_minimal(six):
    a, m, al = six
    R0 = exp_so3(0.4 * np.array([1.0, 1.0, 0.0]))
    F = -m.weight_N * R0[2, :]
    r = al.allocate(F, np.zeros(3))
    assert r.method == "min_norm" and r.feasible
    np.testing.assert_allclose(m.B @ r.thrust_vectors_N.ravel(), np.concatenate([F, np.zeros(3)]), atol=1e-10)
    # Equal share: each vehicle carries F/6 at hover with zero torque.
    np.testing.assert_allclose(r.thrust_vectors_N, np.tile(F / 6, (6, 1)), atol=1e-10)


def test_newton_path_is_exact_and_optimal(six):
    """Where the min-norm point leaves U_T the result is exact and no worse than other feasible points."""
    a, m, al = six
    F = np.array([70.0, 0.0, -88.0])
    tau = np.array([5.0, 5.0, 5.0])
    r = al.allocate(F, tau)
    assert r.method == "newton" and r.feasible
    assert np.linalg.norm(r.residual) <= 1e-7
    assert thrust_set_violation(r.thrust_vectors_N, a) <= 1e-9
    # Optimality: mixing with any other feasible allocation cannot lower the cost (convexity).
    ref_cost = np.sum(r.thrust_vectors_N**2)
    rng = np.random.default_rng(SEED)
    N = np.linalg.svd(m.B)[2][6:].T  # null space of B
    for _ in range(200):
        Y = r.thrust_vectors_N.ravel() + 0.5 * N @ rng.normal(size=N.shape[1])
        if thrust_set_violation(Y.reshape(6, 3), a) <= 0.0:
            assert np.sum(Y**2) >= ref_cost - 1e-6


def test_never_outside_UT_and_infeasible_is_reported(six):
    a, m, al = six
    rng = np.random.default_rng(SEED)
    for _ in range(100):
        F = rng.normal(size=3) * np.array([80.0, 80.0, 150.0])
        tau = rng.normal(size=3) * 20.0
        r = al.allocate(F, tau)
        assert thrust_set_violation(r.thrust_vectors_N, a) <= 1e-9
        np.testing.assert_allclose(r.achieved_wrench - np.concatenate([F, tau]), r.residual, atol=1e-9)
        assert r.feasible == (np.linalg.norm(r.residual) <= 1e-7)
    # Unreachable: like the paper, the wrench is projected onto U_w and that is allocated exactly.
    ws = al.wrench_set
    r = al.allocate([0.0, 0.0, -500.0], [0.0, 0.0, 30.0])
    assert not r.feasible and r.method == "projected_Uw"
    np.testing.assert_allclose(r.achieved_wrench, [0, 0, -ws.F_z_centre_N - ws.F_m_z_N, 0, 0, ws.tau_m_Nm], atol=1e-6)
    up = al.allocate([0.0, 0.0, 50.0], [0.0, 0.0, 0.0])  # vehicles cannot push down
    assert not up.feasible and ws.contains(up.achieved_wrench[:3], up.achieved_wrench[3:], tol=1e-6)


def test_projection_jacobian_matches_finite_differences(six):
    a, m, al = six
    rng = np.random.default_rng(SEED)
    for _ in range(50):
        D = rng.normal(size=(6, 3)) * 30.0
        _, J = al._project(D, True)
        h = 1e-6
        for j in range(3):
            dD = np.zeros_like(D)
            dD[:, j] = h
            num = (al._project(D + dD, False)[0] - al._project(D - dD, False)[0]) / (2 * h)
            np.testing.assert_allclose(J[:, :, j], num, atol=1e-5)


def test_level_thrust_gets_the_reference_heading(six):
    """(46) sign decision: a level vehicle's x axis points along psi, not psi + pi."""
    a, m, al = six
    r = al.allocate(-m.weight_N * np.array([0.0, 0.0, 1.0]), np.zeros(3))
    for yaw in (0.0, 0.7, -2.5):
        for c in vehicle_commands(r, np.eye(3), yaw):
            np.testing.assert_allclose(c.rotation_cmd[:, 0], [math.cos(yaw), math.sin(yaw), 0.0], atol=1e-9)


def test_vehicle_commands_follow_45_46(six):
    a, m, al = six
    R0 = exp_so3(np.array([0.3, -0.2, 0.5]))
    F = -m.weight_N * R0[2, :] + np.array([5.0, -3.0, 2.0])
    r = al.allocate(F, np.array([1.0, -2.0, 0.5]))
    yaw = 0.7
    cmds = vehicle_commands(r, R0, yaw)
    for Y, c in zip(r.thrust_vectors_N, cmds):
        Rc = c.rotation_cmd
        np.testing.assert_allclose(Rc.T @ Rc, np.eye(3), atol=1e-12)
        assert np.linalg.det(Rc) == pytest.approx(1.0)
        assert c.thrust_N == pytest.approx(np.linalg.norm(Y))  # (45)
        np.testing.assert_allclose(-c.thrust_N * R0.T @ Rc[:, 2], Y, atol=1e-10)  # PAPER-NOTES 4
        assert Rc[:, 1] @ np.array([math.cos(yaw), math.sin(yaw), 0.0]) == pytest.approx(0.0, abs=1e-12)  # (46)
        assert (R0.T @ Rc)[2, 2] >= a.joint_cos_min - 1e-9  # joint range (14)
    # Commanded body rate: finite difference of successive commands.
    dt = 0.01
    spin = np.array([0.0, 0.0, 0.2])
    later = vehicle_commands(r, R0 @ exp_so3(spin * dt), yaw + 0.0, cmds, dt)
    for c0, c1 in zip(cmds, later):
        np.testing.assert_allclose(c1.body_rate_cmd_rad_s, log_so3(c0.rotation_cmd.T @ c1.rotation_cmd) / dt)
    with pytest.raises(ValueError, match="dt_s must be > 0"):
        vehicle_commands(r, R0, yaw, cmds, 0.0)


def test_zero_thrust_vehicle_keeps_home_attitude(six):
    a, m, al = six
    from mavts_controller.allocation import AllocationResult

    r = AllocationResult(np.zeros((6, 3)), True, np.zeros(6), "min_norm", 0, np.zeros(6))
    R0 = exp_so3([0.1, 0.0, 0.0])
    for c in vehicle_commands(r, R0, 0.0):
        np.testing.assert_allclose(c.rotation_cmd[:, 2], R0[:, 2], atol=1e-12)


def test_bad_input_and_module_function(six):
    a, m, _ = six
    with pytest.raises(ValueError, match="finite"):
        allocate([np.nan, 0, 0], [0, 0, 0], m, a)
    assert allocate([0, 0, -100.0], [0, 0, 0], m, a).feasible

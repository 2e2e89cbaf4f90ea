"""Ancillary feedback (32)-(34): zero-error consistency and the error dynamics it creates."""
import numpy as np
import pytest
from mavts_controller.feedback import NominalPoint, ancillary_wrench, ancillary_wrench_arrays, nominal_angular_accel
from mavts_controller.lipschitz import eta1
from mavts_controller.so3 import attitude_error, exp_so3
from mavts_controller.state import LoadState

SEED = 31


@pytest.fixture(scope="module")
def sys6(paper_airframe, paper_model):
    return paper_airframe, paper_model


def _nominal(rng, m):
    R = exp_so3(0.4 * np.array([1.0, 1.0, 0.0]) + 0.05 * rng.normal(size=3))
    w = 0.3 * rng.normal(size=3)
    tau = rng.normal(size=3)
    F = -m.weight_N * R[2, :] + rng.normal(size=3)
    return NominalPoint(rng.normal(size=3), R, rng.normal(size=3), w, F, tau, nominal_angular_accel(w, tau, m))


def test_zero_tracking_error_returns_the_nominal_wrench(sys6):
    a, m = sys6
    rng = np.random.default_rng(SEED)
    for _ in range(20):
        nom = _nominal(rng, m)
        state = LoadState(nom.position_m, nom.rotation, nom.velocity_m_s, nom.angular_velocity_rad_s)
        F, tau = ancillary_wrench(state, nom, m, a.gains)
        np.testing.assert_allclose(F, nom.force_N, atol=1e-12)
        np.testing.assert_allclose(tau, nom.torque_Nm, atol=1e-12)


def test_translational_error_dynamics_are_linear(sys6):
    """(1/m)(R0 F_0d - R_bar F_bar) = -(k3 p~ + k4 v~)/m + (R0 - R_bar) F_bar/m exactly."""
    a, m = sys6
    rng = np.random.default_rng(SEED)
    nom = _nominal(rng, m)
    R0 = nom.rotation @ exp_so3(0.1 * rng.normal(size=3))
    p0 = nom.position_m + rng.normal(size=3)
    v0 = nom.velocity_m_s + rng.normal(size=3)
    F, _ = ancillary_wrench_arrays(p0, R0, v0, np.zeros(3), nom, m.M_t_kg_m2, m.m_t_kg, a.gains)
    lhs = (R0 @ F - nom.rotation @ nom.force_N) / m.m_t_kg
    g = a.gains
    rhs = (-(g.k3 * (p0 - nom.position_m) + g.k4 * (v0 - nom.velocity_m_s)) + (R0 - nom.rotation) @ nom.force_N) / m.m_t_kg
    np.testing.assert_allclose(lhs, rhs, atol=1e-12)


def test_rate_error_dynamics_match_the_derivation(sys6):
    """Along the true dynamics, d e_w/dt = -k2 M^-1 e_w + eta1(w_r) - eta1(w0) (no disturbance)."""
    a, m = sys6
    g = a.gains
    M, Minv = m.M_t_kg_m2, m.M_t_inv
    rng = np.random.default_rng(SEED + 1)
    nom0 = _nominal(rng, m)
    R = nom0.rotation @ exp_so3(0.2 * rng.normal(size=3))
    w = nom0.angular_velocity_rad_s + 0.2 * rng.normal(size=3)

    def rate_error(R, w, nom):
        Q = R.T @ nom.rotation
        w_r = Q @ nom.angular_velocity_rad_s + g.k1 * attitude_error(R, nom.rotation)
        return w - w_r, w_r

    def advance(nom, h):
        wb = nom.angular_velocity_rad_s + h * nom.angular_accel_rad_s2
        return NominalPoint(nom.position_m, nom.rotation @ exp_so3(h * nom.angular_velocity_rad_s), nom.velocity_m_s,
                            wb, nom.force_N, nom.torque_Nm, nominal_angular_accel(wb, nom.torque_Nm, m))

    _, tau = ancillary_wrench_arrays(np.zeros(3), R, np.zeros(3), w, nom0, M, m.m_t_kg, g)
    w_dot = Minv @ (tau - np.cross(w, M @ w))
    h = 1e-6
    e0, w_r = rate_error(R, w, nom0)
    e_plus, _ = rate_error(R @ exp_so3(h * w), w + h * w_dot, advance(nom0, h))
    e_minus, _ = rate_error(R @ exp_so3(-h * w), w - h * w_dot, advance(nom0, -h))
    numeric = (e_plus - e_minus) / (2 * h)
    predicted = -g.k2 * Minv @ e0 + eta1(w_r, M) - eta1(w, M)
    np.testing.assert_allclose(numeric, predicted, rtol=1e-5, atol=1e-6)


def test_world_position_error_maps_to_body_force(sys6):
    a, m = sys6
    rng = np.random.default_rng(SEED)
    nom = _nominal(rng, m)
    dp = np.array([0.1, 0.0, 0.0])
    state = LoadState(nom.position_m + dp, nom.rotation, nom.velocity_m_s, nom.angular_velocity_rad_s)
    F, _ = ancillary_wrench(state, nom, m, a.gains)
    np.testing.assert_allclose(nom.rotation @ (F - nom.force_N), -a.gains.k3 * dp, atol=1e-12)


def test_nominal_point_shape_check():
    with pytest.raises(ValueError, match=r"NominalPoint.rotation must have shape \(3, 3\)"):
        NominalPoint(np.zeros(3), np.eye(2), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))

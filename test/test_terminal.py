"""Terminal laws (47)-(48), (51)-(52) and sets Omega_r, Omega_t (Props. 3, 4)."""
import dataclasses
import math

import numpy as np
import pytest
from mavts_controller.airframe import build_system_model, load_airframe
from mavts_controller.array_ops import casadi_ops
from mavts_controller.so3 import exp_so3
from mavts_controller.tube import compute_tube, tightened_sets
from mavts_controller.wrench_set import admissible_wrench_set

from mavts_controller import terminal as term

SEED = 53
DT_S = 1e-3
E3 = np.array([0.0, 0.0, 1.0])


@pytest.fixture(scope="module")
def setup():
    a = load_airframe("paper_6quad")
    m = build_system_model(a)
    ws = admissible_wrench_set(m, a)
    tight = tightened_sets(a, ws, compute_tube(m, a, ws))
    eps_r, eps_t = term.terminal_levels(m, a, ws, None, tight)
    return a, m, tight, eps_r, eps_t


def test_casadi_and_numpy_agree(setup):
    a, m, *_ = setup
    ops = casadi_ops()
    ca = ops.ca
    R, Rd = ca.SX.sym("R", 3, 3), ca.SX.sym("Rd", 3, 3)
    w, pe, v = ca.SX.sym("w", 3), ca.SX.sym("pe", 3), ca.SX.sym("v", 3)
    M = ca.DM(np.asarray(m.M_t_kg_m2))
    f = ca.Function("f", [R, Rd, w, pe, v], [
        term.terminal_torque(R, w, Rd, M, a.gains, ops),
        term.terminal_force(R, pe, v, m.m_t_kg, m.gravity_m_s2, a.gains, ops),
        term.rotational_value(R, w, Rd, a.gains, ops),
        term.translational_value(pe, v, a.gains, ops),
    ])
    rng = np.random.default_rng(SEED)
    for _ in range(5):
        Rn, Rdn = exp_so3(rng.normal(size=3)), exp_so3(rng.normal(size=3))
        wn, pen, vn = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        out = f(Rn, Rdn, wn, pen, vn)
        np.testing.assert_allclose(np.array(out[0]).ravel(), term.terminal_torque(Rn, wn, Rdn, m.M_t_kg_m2, a.gains), atol=1e-12)
        np.testing.assert_allclose(np.array(out[1]).ravel(), term.terminal_force(Rn, pen, vn, m.m_t_kg, m.gravity_m_s2, a.gains), atol=1e-10)
        assert float(out[2]) == pytest.approx(term.rotational_value(Rn, wn, Rdn, a.gains), rel=1e-12)
        assert float(out[3]) == pytest.approx(term.translational_value(pen, vn, a.gains), rel=1e-12)


def _boundary_start_rot(rng, eps_r, a, R_d):
    """A state with V_r = eps_r (scaled along a random direction)."""
    axis, w_dir = rng.normal(size=3), rng.normal(size=3)
    for s in np.linspace(1.0, 0.0, 2001):
        R = R_d @ exp_so3(s * 0.5 * axis / np.linalg.norm(axis))
        w = s * 0.5 * w_dir
        if term.rotational_value(R, w, R_d, a.gains) <= eps_r:
            return R, w
    raise AssertionError("no start found")


def test_omega_r_is_invariant_and_inputs_stay_admissible(setup):
    a, m, tight, eps_r, _ = setup
    M, Minv = m.M_t_kg_m2, m.M_t_inv
    R_d = exp_so3(-0.6 * np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0))
    rng = np.random.default_rng(SEED)
    for _ in range(3):
        R, w = _boundary_start_rot(rng, eps_r, a, R_d)
        V_prev = term.rotational_value(R, w, R_d, a.gains)
        assert V_prev >= 0.9 * eps_r
        for _ in range(int(1.5 / DT_S)):
            tau = term.terminal_torque(R, w, R_d, M, a.gains)
            assert np.linalg.norm(tau) <= tight.tau_bar_m_Nm + 1e-9  # Prop. 3, 3)
            assert np.linalg.norm(w) <= tight.omega_bar_max_rad_s + 1e-9
            N_r = term.rotational_stage_cost(R, w, R_d, tau, a.gains)
            w_dot = Minv @ (tau - np.cross(w, M @ w))
            R_new, w_new = R @ exp_so3(DT_S * w), w + DT_S * w_dot
            V = term.rotational_value(R_new, w_new, R_d, a.gains)
            assert (V - V_prev) / DT_S + N_r <= 1e-3 * eps_r  # Prop. 3, 2) (up to Euler error)
            assert V <= eps_r * (1 + 1e-6)  # Prop. 3, 1)
            R, w, V_prev = R_new, w_new, V


def test_omega_t_is_invariant_and_force_stays_admissible(setup):
    a, m, tight, _, eps_t = setup
    g = a.gains
    R_bar = exp_so3(-0.6 * np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0))  # goal attitude (in the band)
    rng = np.random.default_rng(SEED)
    ws = tight.nominal_wrench_set
    for _ in range(3):
        d = rng.normal(size=6)
        x = d / math.sqrt(term.translational_value(d[:3], d[3:], g) / eps_t**2)
        p, v = x[:3].copy(), x[3:].copy()
        V_prev = term.translational_value(p, v, g)
        assert V_prev == pytest.approx(eps_t**2)
        for _ in range(int(2.0 / DT_S)):
            F = term.terminal_force(R_bar, p, v, m.m_t_kg, m.gravity_m_s2, g)
            assert ws.contains(F, np.zeros(3), tol=1e-9)  # Prop. 4, 3)
            N_t = term.translational_stage_cost(R_bar, p, v, F, m.m_t_kg, m.gravity_m_s2, g)
            acc = m.gravity_m_s2 * E3 + R_bar @ F / m.m_t_kg
            p, v = p + DT_S * v, v + DT_S * acc
            V = term.translational_value(p, v, g)
            assert (V - V_prev) / DT_S + N_t <= 1e-3 * eps_t**2
            assert V <= eps_t**2 * (1 + 1e-6)
            V_prev = V


def test_gain_conditions(setup):
    a = setup[0]
    with pytest.raises(ValueError, match=r"Prop. 3 condition 4 k6 k7 h11"):
        term.check_terminal_gains(dataclasses.replace(a.gains, k6=0.1, k7=0.1))
    with pytest.raises(ValueError, match=r"Prop. 4 condition 4 k8 k9 h22"):
        term.check_terminal_gains(dataclasses.replace(a.gains, k8=0.1, k9=0.1))
    with pytest.raises(ValueError, match="Omega_t is empty"):
        term.translational_level(10.0, 9.81, a.gains, 10.0, 1.0, 90.0, 0.8, 0.85)


def test_gyroscopic_constant_bounds_samples(setup):
    M = setup[1].M_t_kg_m2
    c2 = term.gyroscopic_constant(M)
    rng = np.random.default_rng(SEED)
    U = rng.normal(size=(5000, 3))
    U /= np.linalg.norm(U, axis=1, keepdims=True)
    vals = np.linalg.norm(np.cross(U, U @ M.T), axis=1)
    assert vals.max() <= c2 + 1e-12 and vals.max() >= 0.99 * c2

"""Terminal laws (47)-(48), (51)-(52) as the NMPC runs them, and the sets Ω_r, Ω_t (Props. 3, 4).

The laws under test are the live ones (``mpc.terminal.terminal_wrench``, with the NMPC's weights). They are
checked against the paper's statements written out here independently: the error dynamics the laws are built
to produce ((49): d/dt(ω − ω_d) = −k7(ω − ω_d); translation: d/dt(v − v_d) = −k9(v − v_d)), the decrease
dV/dt + N ≤ 0 with the stage costs N_r, N_t of Props. 3-4, invariance of the level sets, and inputs inside the
tightened set.
"""
import dataclasses
import math

import numpy as np
import pytest
from mavts_controller.airframe import build_system_model, load_airframe
from mavts_controller.mpc import configure
from mavts_controller.mpc import model as nm
from mavts_controller.mpc.terminal import terminal_values, terminal_wrench
from mavts_controller.so3 import exp_so3, hat
from mavts_controller.tube import compute_tube, tightened_sets
from mavts_controller.wrench_set import admissible_wrench_set

from mavts_controller import terminal as term
from support.scopes import shared_scope

SEED = 53
DT_S = 1e-3
E3 = np.array([0.0, 0.0, 1.0])
GOAL_R = exp_so3(-0.6 * np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0))  # the paper's goal attitude (in the band)


@pytest.fixture(scope=shared_scope)
def setup():
    a = load_airframe("paper_6quad")
    m = build_system_model(a)
    ws = admissible_wrench_set(m, a)
    tight = tightened_sets(a, ws, compute_tube(m, a, ws))
    w = configure.mpc_weights(a)
    eps_r, eps_t = term.terminal_levels(m, a, ws, None, tight, w)
    return a, m, tight, w, configure.nominal_model(m), eps_r, eps_t


def _split(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return u[:3], u[3:]


def _e_paper(R: np.ndarray, R_d: np.ndarray) -> np.ndarray:
    """The attitude error written from its definition (47)'s text: ½(RᵀR_d − R_dᵀR)^∨ (so3's sign)."""
    S = R.T @ R_d - R_d.T @ R
    return 0.5 * np.array([S[2, 1], S[0, 2], S[1, 0]])


def _stage_costs(w, m, R, R_d, omega, tau, p_e, v, F):
    """N_r, N_t of Props. 3, 4 from the paper's formulas (ω_d = k6 e with e of :func:`_e_paper`)."""
    e = _e_paper(R, R_d)
    omega_e = omega - w.k6 * e
    v_e = v + w.k8 * p_e
    dF = F + m.m_t_kg * m.gravity_m_s2 * R.T @ E3
    N_r = w.q11 * e @ e + w.q12 * omega_e @ omega_e + w.r1 * tau @ tau
    N_t = w.q21 * p_e @ p_e + w.q22 * v_e @ v_e + w.r2 * dF @ dF
    return N_r, N_t


def _load_derivatives(m, R, omega, u):
    """(v̇, ω̇) of the load under wrench u = (F, τ) in {F_c}: (21) without disturbance."""
    F, tau = _split(u)
    M = np.asarray(m.M_t_kg_m2)
    v_dot = m.gravity_m_s2 * E3 + R @ F / m.m_t_kg
    omega_dot = np.linalg.solve(M, tau - np.cross(omega, M @ omega))
    return v_dot, omega_dot


def test_the_laws_produce_the_error_dynamics_they_are_built_for(setup):
    """(49) and its translational twin hold exactly along the live law at random states."""
    a, m, _tight, w, model, *_ = setup
    rng = np.random.default_rng(SEED)
    for _ in range(20):
        R, R_d = exp_so3(rng.normal(size=3)), exp_so3(rng.normal(size=3))
        p, v, omega = rng.normal(size=3), rng.normal(size=3), 0.5 * rng.normal(size=3)
        u = terminal_wrench(nm.pack_state(p, R, v, omega), np.zeros(3), R_d, w, model)
        v_dot, omega_dot = _load_derivatives(m, R, omega, u)
        # rotation: ω_d = k6 e, ė from Ṙ = R ω̂ by finite differences of the definition
        h = 1e-6
        e_dot = (_e_paper(R @ exp_so3(h * omega), R_d) - _e_paper(R @ exp_so3(-h * omega), R_d)) / (2 * h)
        omega_e = omega - w.k6 * _e_paper(R, R_d)
        np.testing.assert_allclose(omega_dot - w.k6 * e_dot, -w.k7 * omega_e, atol=1e-6)
        # translation: v_d = −k8 p_e
        np.testing.assert_allclose(v_dot - (-w.k8 * v), -w.k9 * (v + w.k8 * p), atol=1e-9)


def test_the_values_are_the_paper_lyapunov_functions(setup):
    _a, _m, _tight, w, _model, *_ = setup
    rng = np.random.default_rng(SEED + 1)
    for _ in range(10):
        R, R_d = exp_so3(rng.normal(size=3)), exp_so3(rng.normal(size=3))
        p_e, v, omega = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        V_r, V_t = terminal_values(nm.pack_state(p_e, R, v, omega), np.zeros(3), R_d, w)
        omega_e = omega - w.k6 * _e_paper(R, R_d)
        assert V_r == pytest.approx(0.5 * np.trace(np.eye(3) - R_d.T @ R) + 0.5 * w.h11 * omega_e @ omega_e,
                                    rel=1e-12)
        v_e = v + w.k8 * p_e
        assert V_t == pytest.approx(0.5 * (w.h21 * p_e @ p_e + w.h22 * v_e @ v_e), rel=1e-12)


def _boundary_start_rot(rng, eps_r, w, R_d):
    """A state with V_r just under eps_r (scaled along a random direction)."""
    axis, w_dir = rng.normal(size=3), rng.normal(size=3)
    for s in np.linspace(1.0, 0.0, 2001):
        R = R_d @ exp_so3(s * 0.5 * axis / np.linalg.norm(axis))
        omega = s * 0.5 * w_dir
        if terminal_values(nm.pack_state(np.zeros(3), R, np.zeros(3), omega), np.zeros(3), R_d, w)[0] <= eps_r:
            return R, omega
    raise AssertionError("no start found")


def test_omega_r_is_invariant_and_inputs_stay_admissible(setup):
    _a, m, tight, w, model, eps_r, _ = setup
    rng = np.random.default_rng(SEED)
    zero = np.zeros(3)
    for _ in range(3):
        R, omega = _boundary_start_rot(rng, eps_r, w, GOAL_R)
        V_prev = terminal_values(nm.pack_state(zero, R, zero, omega), zero, GOAL_R, w)[0]
        assert V_prev >= 0.9 * eps_r
        for _ in range(int(1.5 / DT_S)):
            u = terminal_wrench(nm.pack_state(zero, R, zero, omega), zero, GOAL_R, w, model)
            tau = u[3:]
            assert np.linalg.norm(tau) <= tight.tau_bar_m_Nm + 1e-9  # Prop. 3, 3)
            assert np.linalg.norm(omega) <= tight.omega_bar_max_rad_s + 1e-9
            N_r, _ = _stage_costs(w, m, R, GOAL_R, omega, tau, zero, zero, u[:3])
            _, omega_dot = _load_derivatives(m, R, omega, u)
            R, omega = R @ exp_so3(DT_S * omega), omega + DT_S * omega_dot
            V = terminal_values(nm.pack_state(zero, R, zero, omega), zero, GOAL_R, w)[0]
            assert (V - V_prev) / DT_S + N_r <= 1e-3 * eps_r  # Prop. 3, 2) (up to Euler error)
            assert V <= eps_r * (1 + 1e-6)  # Prop. 3, 1)
            V_prev = V


def test_omega_t_is_invariant_and_force_stays_admissible(setup):
    _a, m, tight, w, model, _, eps_t = setup
    rng = np.random.default_rng(SEED)
    ws = tight.nominal_wrench_set
    zero = np.zeros(3)
    for _ in range(3):
        d = rng.normal(size=6)
        V0 = terminal_values(nm.pack_state(d[:3], GOAL_R, d[3:], zero), zero, GOAL_R, w)[1]
        x = d / math.sqrt(V0 / eps_t**2)
        p, v = x[:3].copy(), x[3:].copy()
        V_prev = terminal_values(nm.pack_state(p, GOAL_R, v, zero), zero, GOAL_R, w)[1]
        assert V_prev == pytest.approx(eps_t**2)
        for _ in range(int(2.0 / DT_S)):
            u = terminal_wrench(nm.pack_state(p, GOAL_R, v, zero), zero, GOAL_R, w, model)
            F = u[:3]
            assert ws.contains(F, np.zeros(3), tol=1e-9)  # Prop. 4, 3)
            _, N_t = _stage_costs(w, m, GOAL_R, GOAL_R, zero, u[3:], p, v, F)
            v_dot, _ = _load_derivatives(m, GOAL_R, zero, u)
            p, v = p + DT_S * v, v + DT_S * v_dot
            V = terminal_values(nm.pack_state(p, GOAL_R, v, zero), zero, GOAL_R, w)[1]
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
    M = np.asarray(setup[1].M_t_kg_m2)
    c2 = term.gyroscopic_constant(M)
    rng = np.random.default_rng(SEED)
    U = rng.normal(size=(5000, 3))
    U /= np.linalg.norm(U, axis=1, keepdims=True)
    vals = np.linalg.norm(np.cross(U, U @ M.T), axis=1)
    assert vals.max() <= c2 + 1e-12 and vals.max() >= 0.99 * c2


def test_hat_of_the_error_convention_matches_so3(setup):
    """The test's own e (from the definition) is so3's attitude error, so the checks above use the paper's e."""
    from mavts_controller.so3 import attitude_error
    rng = np.random.default_rng(SEED + 2)
    for _ in range(5):
        R, R_d = exp_so3(rng.normal(size=3)), exp_so3(rng.normal(size=3))
        np.testing.assert_allclose(_e_paper(R, R_d), attitude_error(R, R_d), atol=1e-12)
        np.testing.assert_allclose(hat(_e_paper(R, R_d)), 0.5 * (R.T @ R_d - R_d.T @ R), atol=1e-12)

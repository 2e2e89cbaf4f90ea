"""Prop. 2 (ours): Lipschitz constants, disturbance budget, gain conditions, and
sampled closed-loop error trajectories staying inside the computed tube."""
import dataclasses
import math

import numpy as np
import pytest
from mavts_controller.feedback import NominalPoint, ancillary_wrench_arrays
from mavts_controller.lipschitz import eta1, eta2, lipschitz_L1, lipschitz_L3
from mavts_controller.so3 import attitude_error, exp_so3
from mavts_controller.tube import compute_tube, disturbance_budget, second_order_l1_norms, tightened_sets, tube_analysis
from mavts_controller.wrench_set import admissible_wrench_set
from support.scopes import shared_scope

SEED = 23
DT_S = 1e-3
E3 = np.array([0.0, 0.0, 1.0])


@pytest.fixture(scope=shared_scope)  # built per test in mutmut's coverage pass (docs/mutation.md)
def six(paper_airframe, paper_model):
    ws = admissible_wrench_set(paper_model, paper_airframe)
    return paper_airframe, paper_model, ws, tube_analysis(paper_model, paper_airframe, ws)


@pytest.mark.parametrize("which", ["L1", "L3"])
def test_lipschitz_constants_bound_sampled_quotients(six, which):
    a, m, _, ta = six
    M = m.M_t_kg_m2
    f, L = (eta1, ta.L1) if which == "L1" else (eta2, ta.L3)
    rng = np.random.default_rng(SEED)
    X = rng.normal(size=(20000, 3))
    X *= (rng.uniform(0, 1, size=(20000, 1)) ** (1 / 3)) / np.linalg.norm(X, axis=1, keepdims=True)
    Y = X + 1e-3 * rng.normal(size=X.shape)
    Y /= np.maximum(1.0, np.linalg.norm(Y, axis=1, keepdims=True))
    q = np.array([np.linalg.norm(f(x, M) - f(y, M)) / np.linalg.norm(x - y) for x, y in zip(X[:4000], Y[:4000])])
    assert q.max() <= L * (1 + 1e-9)
    assert q.max() >= 0.9 * L  # and it is not loose
    # scaling: the constants are linear in omega_m
    assert lipschitz_L1(M, 2.0) == pytest.approx(2.0 * lipschitz_L1(M, 1.0), rel=1e-6)
    assert lipschitz_L3(M, 1.0) == pytest.approx(ta.L3, rel=1e-9)


def test_disturbance_budget_has_consistent_units(six):
    a, m, _, ta = six
    d = disturbance_budget(m, a)
    T_m, dR = a.vehicle.max_thrust_N, a.disturbance_bounds.attitude_tracking_delta_R
    assert d.L_F_N == pytest.approx(6 * T_m * dR)
    assert d.L_tau_Nm == pytest.approx(sum(np.linalg.norm(m.l_m, axis=1)) * T_m * dR)
    db = a.disturbance_bounds
    assert d.b_t_m_s2 == pytest.approx(db.b_0t_m_s2 + d.L_F_N / m.m_t_kg)  # m/s^2 + N/kg
    assert d.b_r_rad_s2 == pytest.approx(db.b_0r_rad_s2 + d.L_tau_Nm / np.linalg.eigvalsh(m.M_t_kg_m2)[0])
    assert d.delta_R_prop1 > d.delta_R  # Prop. 1's bound is far looser than the configured one


def test_tube_is_comparable_to_the_paper(six):
    r = six[3].radii
    assert r.attitude_error == pytest.approx(0.1563, abs=0.02)  # paper 0.1563
    assert 0.15 <= r.position_m <= 0.3033  # paper 0.3033 m


def test_effective_disturbance_rule(six):
    """YAML bounds follow b = 4 sqrt(h/T), h = 10 ms, T = loop time constant (docs 4)."""
    a = six[0]
    h = 0.01
    assert a.disturbance_bounds.b_0t_m_s2 == pytest.approx(4 * np.sqrt(h / 0.28), abs=0.02)
    assert a.disturbance_bounds.b_0r_rad_s2 == pytest.approx(4 * np.sqrt(h * a.gains.k1), abs=0.02)
    # With the worst-case sqrt(3) of PAPER-NOTES 8 these gains violate Prop. 2 (documented).
    worst = dataclasses.replace(a.disturbance_bounds, b_0t_m_s2=np.sqrt(3), b_0r_rad_s2=np.sqrt(3))
    with pytest.raises(ValueError, match="rate tube"):
        compute_tube(six[1], dataclasses.replace(a, disturbance_bounds=worst), six[2])


def test_second_order_l1_norms_match_closed_forms():
    # Critically damped: h_p >= 0 so |h_p|_1 = 1/a; |h_v|_1 = 2 max h_p = 2/(e w_n).
    m, wn = 2.0, 3.0
    n_p, n_v, n_f = second_order_l1_norms(m * wn**2, 2 * m * wn, m)
    assert n_p == pytest.approx(1 / wn**2, rel=1e-5)
    assert n_v == pytest.approx(2 / (math.e * wn), rel=1e-4)
    assert n_f >= m * (1 - 1e-6)  # |T|_1 >= |T(0)| = 1 in units of m


@pytest.mark.parametrize(
    "change, match",
    [
        ({"k2": 2.0}, r"beta2 = k2/lambda_max\(M_t\) - L1 = .* must be > 0"),
        ({"k1": 0.2}, r"beta1 = k1 - E_w = .* must be > 0"),
        ({"k2": 6.0}, r"rate tube k1 L_R \+ E_w = .* must be < omega_max"),
    ],
)
def test_gain_conditions_raise_naming_the_condition(six, change, match):
    a, m, ws, _ = six
    bad = dataclasses.replace(a, gains=dataclasses.replace(a.gains, **change))
    with pytest.raises(ValueError, match=match):
        compute_tube(m, bad, ws)


def test_tightened_sets(six):
    a, m, ws, ta = six
    t = tightened_sets(a, ws, ta.radii)
    assert t.obstacle_inflation_m == ta.radii.position_m
    assert t.omega_bar_max_rad_s == pytest.approx(a.limits.omega_max_rad_s - ta.radii.angular_velocity_rad_s)
    assert t.F_bar_m_h_N == pytest.approx(ws.F_m_h_N - t.force_tightening_N)
    assert t.tau_bar_m_Nm == pytest.approx(ws.tau_m_Nm - t.torque_tightening_Nm)
    # PAPER-NOTES 3: the tube is wider than the band, so the literal tightening is empty.
    assert t.tilt_band_literal_empty
    lo, hi = t.tilt_cos_band
    assert a.limits.tilt_cos_min < lo < hi < a.limits.tilt_cos_max
    # With the paper's disturbances the input tube does not fit (reported, not hidden).
    assert not t.input_tightening_complete
    # The nominal set still holds the load at the band edge.
    assert t.F_bar_m_h_N >= 0.6 * m.weight_N
    small = dataclasses.replace(ta.radii, force_N=1.0, torque_Nm=0.5)
    assert tightened_sets(a, ws, small).input_tightening_complete
    greedy = dataclasses.replace(a, tightening=dataclasses.replace(a.tightening, force_cap_N=20.0))
    with pytest.raises(ValueError, match="cannot hold the load in the tilt band"):
        tightened_sets(greedy, ws, ta.radii)


def _nominal(t, R_bar, m):
    """A smooth nominal in the band: rate <= 0.3 rad/s, small accelerations."""
    w = 0.25 * np.array([math.sin(0.7 * t), math.cos(0.5 * t), 0.5 * math.sin(0.3 * t)])
    wd = 0.25 * np.array([0.7 * math.cos(0.7 * t), -0.5 * math.sin(0.5 * t), 0.15 * math.cos(0.3 * t)])
    acc = 0.2 * np.array([math.sin(0.4 * t), math.cos(0.3 * t), 0.3 * math.sin(0.2 * t)])
    F = m.m_t_kg * R_bar.T @ (acc - m.gravity_m_s2 * E3)
    tau = m.M_t_kg_m2 @ wd + np.cross(w, m.M_t_kg_m2 @ w)
    return w, wd, acc, F, tau


@pytest.mark.parametrize("mode", ["adversarial", "random"])
def test_sampled_error_trajectories_stay_inside_the_tube(six, mode):
    """Actual load (30) under (32)-(34) around a nominal of (21), |d_t| <= b_t, |d_r| <= b_r."""
    a, m, ws, ta = six
    r = ta.radii
    b_t, b_r = ta.disturbance.b_t_m_s2, ta.disturbance.b_r_rad_s2
    M, Minv = m.M_t_kg_m2, m.M_t_inv
    rng = np.random.default_rng(SEED if mode == "random" else SEED + 1)
    R_bar = exp_so3(0.4 * np.array([1.0, 1.0, 0.0]))
    p_bar, v_bar = np.zeros(3), np.zeros(3)
    R, p, v, w = R_bar.copy(), p_bar.copy(), v_bar.copy(), np.zeros(3)
    w_bar = _nominal(0.0, R_bar, m)[0]
    w = w_bar.copy()
    worst = dict.fromkeys(["e", "rate", "p", "v", "F", "tau"], 0.0)
    d_t_dir, d_r_dir = rng.normal(size=3), rng.normal(size=3)
    for k in range(int(4.0 / DT_S)):
        t = k * DT_S
        w_bar, wd_bar, acc_bar, F_bar, tau_bar = _nominal(t, R_bar, m)
        nom = NominalPoint(p_bar, R_bar, v_bar, w_bar, F_bar, tau_bar, wd_bar)
        F, tau = ancillary_wrench_arrays(p, R, v, w, nom, M, m.m_t_kg, a.gains)
        Q = R.T @ R_bar
        e_w = w - (Q @ w_bar + a.gains.k1 * attitude_error(R, R_bar))
        if mode == "adversarial":  # push every error outwards
            d_r = b_r * e_w / max(np.linalg.norm(e_w), 1e-12)
            dv = v - v_bar
            d_t = b_t * dv / max(np.linalg.norm(dv), 1e-12) if np.linalg.norm(dv) > 1e-9 else b_t * E3
        else:
            if k % 200 == 0:
                d_t_dir, d_r_dir = rng.normal(size=3), rng.normal(size=3)
            d_t = b_t * d_t_dir / np.linalg.norm(d_t_dir)
            d_r = b_r * d_r_dir / np.linalg.norm(d_r_dir)
        worst["e"] = max(worst["e"], np.linalg.norm(attitude_error(R, R_bar)))
        worst["rate"] = max(worst["rate"], np.linalg.norm(w - Q @ w_bar))
        worst["p"] = max(worst["p"], np.linalg.norm(p - p_bar))
        worst["v"] = max(worst["v"], np.linalg.norm(v - v_bar))
        worst["F"] = max(worst["F"], np.linalg.norm(F - F_bar))
        worst["tau"] = max(worst["tau"], np.linalg.norm(tau - Q.T @ tau_bar))
        # actual (30) and nominal (21), semi-implicit Euler on SO(3)
        v_dot = m.gravity_m_s2 * E3 + R @ F / m.m_t_kg + d_t
        w_dot = Minv @ (tau - np.cross(w, M @ w)) + d_r
        p, v = p + DT_S * v, v + DT_S * v_dot
        R, w = R @ exp_so3(DT_S * w), w + DT_S * w_dot
        p_bar, v_bar = p_bar + DT_S * v_bar, v_bar + DT_S * acc_bar
        R_bar = R_bar @ exp_so3(DT_S * w_bar)
    limits = {"e": r.attitude_error, "rate": r.angular_velocity_rad_s, "p": r.position_m,
              "v": r.velocity_m_s, "F": r.force_N, "tau": r.torque_Nm}
    for key, lim in limits.items():
        assert worst[key] <= lim, (key, worst[key], lim)
    if mode == "adversarial":  # the bounds are not vacuous
        assert worst["e"] >= 0.2 * r.attitude_error and worst["p"] >= 0.2 * r.position_m

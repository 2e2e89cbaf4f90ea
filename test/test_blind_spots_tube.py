"""Every tube radius and tightened set of ``paper_6quad`` against the derivation written out here.

The chain (Lemma 3, (31), our Proposition 2; docs/model_and_sets.md "Tube") is evaluated step by step
from the airframe's numbers, and the peak-to-peak gains of the translational error filter come
from scipy's impulse response on its own grid, not from :func:`tube.second_order_l1_norms`. A radius
scaled by a few per cent, or one term of the torque bound dropped, fails here.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from mavts_controller.lipschitz import lipschitz_L1, lipschitz_L3
from mavts_controller.tube import tightened_sets, tube_analysis
from mavts_controller.wrench_set import admissible_wrench_set
from scipy import signal
from support.scopes import shared_scope

L1_REL = 2e-4  # the module's trapezoid on 20001 points vs scipy's impulse on 200001: both far below this


@pytest.fixture(scope=shared_scope)
def derived(paper_airframe, paper_model) -> dict:
    a, m = paper_airframe, paper_model
    ws = admissible_wrench_set(m, a)
    g, db = a.gains, a.disturbance_bounds
    M = np.asarray(m.M_t_kg_m2)
    T_m, dR = a.vehicle.max_thrust_N, db.attitude_tracking_delta_R
    L_F = m.n * T_m * dR
    L_tau = sum(float(np.linalg.norm(l)) for l in m.l_m) * T_m * dR
    b_t = db.b_0t_m_s2 + L_F / m.m_t_kg
    b_r = db.b_0r_rad_s2 + float(np.linalg.norm(np.linalg.inv(M), 2)) * L_tau
    w_m = a.limits.omega_max_rad_s
    L1, L3 = lipschitz_L1(M, w_m), lipschitz_L3(M, w_m)
    E_w = b_r / (g.k2 / max(np.linalg.eigvalsh(M)) - L1)
    L_R = E_w / g.k1
    theta = math.asin(L_R)
    rate = g.k1 * L_R + E_w
    M_norm = float(np.linalg.norm(M, 2))
    a_max = float(np.linalg.norm(np.linalg.inv(M), 2)) * (ws.tau_m_Nm + L3 * w_m / 2.0)
    torque = (2.0 * M_norm * 2.0 * math.sin(theta / 2.0) * (a_max + w_m**2) + M_norm * (w_m + g.k1) * rate
              + L3 * g.k1 * L_R + g.k2 * E_w)
    F_max = math.hypot(ws.F_m_h_N, ws.F_z_centre_N + ws.F_m_z_N)
    W = b_t + F_max / (m.m_t_kg * math.cos(theta / 2.0)) * L_R
    # p~'' = -(k3 p~ + k4 p~')/m_t + w on each axis: outputs p~, v~ = p~' and the force k3 p~ + k4 v~
    system = signal.StateSpace([[0.0, 1.0], [-g.k3 / m.m_t_kg, -g.k4 / m.m_t_kg]], [[0.0], [1.0]],
                               [[1.0, 0.0], [0.0, 1.0], [g.k3, g.k4]], [[0.0], [0.0], [0.0]])
    t = np.linspace(0.0, 40.0 * m.m_t_kg * 2.0 / g.k4, 200001)
    _, h = signal.impulse(system, T=t)
    gains_l1 = [float(np.trapezoid(np.abs(h[:, k]), t)) for k in range(3)]
    return {"analysis": tube_analysis(m, a, ws), "ws": ws, "airframe": a, "L_R": L_R, "theta": theta,
            "rate": rate, "torque": torque, "E_w": E_w, "W": W, "b_t": b_t, "b_r": b_r,
            "position": gains_l1[0] * W, "velocity": gains_l1[1] * W, "force": gains_l1[2] * W}


def test_the_rotational_radii_follow_the_cascade(derived: dict) -> None:
    r = derived["analysis"].radii
    assert r.attitude_error == pytest.approx(derived["L_R"], rel=1e-12)
    assert r.attitude_angle_rad == pytest.approx(derived["theta"], rel=1e-12)
    assert r.angular_velocity_rad_s == pytest.approx(derived["rate"], rel=1e-12)
    assert r.angular_velocity_rad_s == pytest.approx(2.0 * derived["E_w"], rel=1e-12)
    assert derived["analysis"].rate_error_rad_s == pytest.approx(derived["E_w"], rel=1e-12)
    assert derived["analysis"].disturbance.b_r_rad_s2 == pytest.approx(derived["b_r"], rel=1e-12)


def test_the_torque_radius_has_every_term(derived: dict) -> None:
    assert derived["analysis"].radii.torque_Nm == pytest.approx(derived["torque"], rel=1e-12)


def test_the_translational_radii_are_the_filter_gains_times_the_disturbance(derived: dict) -> None:
    r, analysis = derived["analysis"].radii, derived["analysis"]
    assert analysis.translational_disturbance_m_s2 == pytest.approx(derived["W"], rel=1e-12)
    assert analysis.disturbance.b_t_m_s2 == pytest.approx(derived["b_t"], rel=1e-12)
    assert r.position_m == pytest.approx(derived["position"], rel=L1_REL)
    assert r.velocity_m_s == pytest.approx(derived["velocity"], rel=L1_REL)
    assert r.force_N == pytest.approx(derived["force"], rel=L1_REL)
    # the bounds are inflated, never shrunk, by the quadrature's safety factor
    assert r.position_m >= derived["position"] * (1.0 - 1e-7)


def test_the_tightened_sets_take_off_the_tube(derived: dict) -> None:
    a, ws, r = derived["airframe"], derived["ws"], derived["analysis"].radii
    sets = tightened_sets(a, ws, r)
    assert sets.obstacle_inflation_m == r.position_m
    assert sets.omega_bar_max_rad_s == pytest.approx(a.limits.omega_max_rad_s - r.angular_velocity_rad_s, rel=1e-12)
    margin = 2.0 * math.sin(r.attitude_angle_rad / 2.0)
    assert sets.tilt_cos_margin_tube == pytest.approx(margin, rel=1e-12)
    lo, hi = a.limits.tilt_cos_min + margin, a.limits.tilt_cos_max - margin
    if lo > hi:  # PAPER-NOTES 3: each side shrunk by a fraction of the half-width instead
        shrink = a.tightening.tilt_margin_fraction * 0.5 * (a.limits.tilt_cos_max - a.limits.tilt_cos_min)
        lo, hi = a.limits.tilt_cos_min + shrink, a.limits.tilt_cos_max - shrink
    assert sets.tilt_band_literal_empty is (a.limits.tilt_cos_min + margin > a.limits.tilt_cos_max - margin)
    assert sets.tilt_cos_band == pytest.approx((lo, hi), rel=1e-12)
    dF = min(r.force_N, a.tightening.force_cap_N)
    dtau = min(r.torque_Nm, a.tightening.torque_cap_fraction * ws.tau_m_Nm)
    assert (sets.force_tightening_N, sets.torque_tightening_Nm) == pytest.approx((dF, dtau), rel=1e-12)
    assert sets.tau_bar_m_Nm == pytest.approx(ws.tau_m_Nm - dtau, rel=1e-9)
    assert sets.input_tightening_complete is (dF == r.force_N and dtau == r.torque_Nm)


# ------------------------------------------------------------------ Prop. 1's attitude-tracking bound
K_T_LEMMA2 = 0.2785  # Lemma 2 (Polycarpou's tanh constant)


def prop1_reference(k_i1: float, k_i2: float, eps: float, kappa1: float, gamma1: float, b_a: float) -> float:
    """min over delta > 1/2 of sqrt(2 c*), c* of tube.prop1_attitude_bound's notes, on a fine grid of its own."""
    delta = np.linspace(0.5 + 1e-6, 40.0, 400_001)
    c1 = 3.0 * K_T_LEMMA2 * eps * b_a + delta * kappa1 * gamma1 * b_a ** 2 / 2.0
    c_star = c1 * np.maximum(max(1.0 / (k_i1 - 0.5), 1.0 / (2.0 * k_i2 - 1.0)), delta / (gamma1 * (2.0 * delta - 1.0)))
    inside = c_star <= 1.0  # the bound uses Psi <= |e|^2, which needs Psi <= 1
    return math.sqrt(2.0 * float(c_star[inside].min())) if inside.any() else math.inf


def _airframe(k_i1: float, k_i2: float, eps: float, kappa1: float, gamma1: float, b_a: float):
    from types import SimpleNamespace
    return SimpleNamespace(attitude_gains=SimpleNamespace(k_i1=k_i1, k_i2=k_i2, eps=eps, eps1=eps, kappa1=kappa1,
                                                          gamma1=gamma1),
                           disturbance_bounds=SimpleNamespace(b_a_rad_s2=b_a))


@pytest.mark.parametrize("gains, rel", [
    ((3.0, 2.0, 0.1, 0.1, 1.0, 1.0), 1e-3),   # the delta term decides everywhere: a smooth interior minimum
    ((1.0, 5.0, 0.05, 0.2, 2.0, 0.5), 3e-2),  # the gain term takes over at delta = 4/7: a kink (the grid's step)
])
def test_prop1_bound_is_the_minimum_over_delta(gains: tuple[float, ...], rel: float) -> None:
    from mavts_controller.tube import prop1_attitude_bound
    expected = prop1_reference(*gains)
    got = prop1_attitude_bound(_airframe(*gains))
    assert math.isfinite(expected) and expected * (1.0 - 1e-9) <= got <= expected * (1.0 + rel)


@pytest.mark.parametrize("gains", [
    (0.5, 2.0, 0.1, 0.1, 1.0, 1.0),   # k_i1 = 1/2: the error term does not decrease
    (3.0, 0.5, 0.1, 0.1, 1.0, 1.0),   # k_i2 = 1/2
    (3.0, 2.0, 0.1, 0.1, 1.0, 20.0),  # c* > 1 for every delta: Psi <= 1 not guaranteed
])
def test_prop1_bound_is_infinite_where_the_proof_gives_nothing(gains: tuple[float, ...]) -> None:
    from mavts_controller.tube import prop1_attitude_bound
    assert prop1_attitude_bound(_airframe(*gains)) == math.inf
    if gains[0] > 0.5 and gains[1] > 0.5:  # the reference's own check of the third case
        assert prop1_reference(*gains) == math.inf


# ------------------------------------------------------------------ Prop. 2's conditions, failing one at a time
def _with_gains(airframe, **gains):
    import dataclasses
    return dataclasses.replace(airframe, gains=dataclasses.replace(airframe.gains, **gains))


def test_each_failing_prop2_condition_is_named_with_its_value_bound_and_fix(paper_airframe, paper_model) -> None:
    from mavts_controller.tube import Prop2ConditionError
    a, m = paper_airframe, paper_model
    ws = admissible_wrench_set(m, a)
    M = np.asarray(m.M_t_kg_m2)
    lam_max = float(np.linalg.eigvalsh(M)[-1])
    w_m = a.limits.omega_max_rad_s
    L1 = lipschitz_L1(M, w_m)
    db, T_m = a.disturbance_bounds, a.vehicle.max_thrust_N
    L_tau = sum(float(np.linalg.norm(l)) for l in m.l_m) * T_m * db.attitude_tracking_delta_R
    b_r = db.b_0r_rad_s2 + float(np.linalg.norm(np.linalg.inv(M), 2)) * L_tau

    k2 = 0.5 * lam_max * L1  # beta2 = k2/lambda_max - L1 = -L1/2
    with pytest.raises(Prop2ConditionError, match=r"beta2 = k2/lambda_max\(M_t\) - L1 = .* must be > 0") as error:
        tube_analysis(m, _with_gains(a, k2=k2), ws)
    e = error.value
    assert (e.condition, e.bound) == ("beta2", 0.0)
    assert e.value == pytest.approx(-0.5 * L1, rel=1e-12) and e.margin == e.value
    assert e.needed == {"k2_min": pytest.approx(lam_max * L1, rel=1e-12)}

    e_w = b_r / (a.gains.k2 / lam_max - L1)
    with pytest.raises(Prop2ConditionError, match=r"beta1 = k1 - E_w = .* must be > 0, i.e. L_R") as error:
        tube_analysis(m, _with_gains(a, k1=0.5 * e_w), ws)
    e = error.value
    assert (e.condition, e.bound) == ("beta1", 0.0)
    assert e.value == pytest.approx(-0.5 * e_w, rel=1e-9) and e.margin == e.value
    assert e.needed == {"k1_min": pytest.approx(e_w, rel=1e-9)}

    # The rate tube k1 L_R + E_w = 2 E_w reaches omega_max when k2 = lambda_max (2 b_r / omega_max + L1);
    # a k1 large enough keeps beta1 > 0 there.
    k2_rate = 0.9 * lam_max * (2.0 * b_r / w_m + L1)
    e_w_rate = b_r / (k2_rate / lam_max - L1)
    with pytest.raises(Prop2ConditionError, match=r"rate tube k1 L_R \+ E_w = .* must be < omega_max") as error:
        tube_analysis(m, _with_gains(a, k2=k2_rate, k1=10.0 * e_w_rate), ws)
    e = error.value
    assert (e.condition, e.bound) == ("rate_tube", w_m)
    assert e.value == pytest.approx(2.0 * e_w_rate, rel=1e-9) and e.margin == pytest.approx(w_m - 2.0 * e_w_rate)
    assert e.needed["k2_min"] == pytest.approx(lam_max * (2.0 * b_r / w_m + L1), rel=1e-12)
    assert e.needed["b_r_max_rad_s2"] == pytest.approx((k2_rate / lam_max - L1) * w_m / 2.0, rel=1e-12)
    # Just inside every condition: a tube, no error.
    assert tube_analysis(m, _with_gains(a, k2=1.01 * lam_max * (2.0 * b_r / w_m + L1), k1=10.0 * e_w_rate),
                         ws).radii.angular_velocity_rad_s < w_m

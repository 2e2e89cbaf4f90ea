"""Every tube radius and tightened set of ``paper_6quad`` against the derivation written out here.

The chain (Lemma 3, (31), our Proposition 2; docs/model_and_sets.md "Tube") is evaluated step by step
from the airframe's numbers, and the peak-to-peak gains of the translational error filter come
from scipy's impulse response on its own grid, not from :func:`tube.second_order_l1_norms`. A radius
scaled by a few per cent, or one term of the torque bound dropped, fails here.

Beyond the paper's numbers: the chain again at omega_max = 2 rad/s (at 1 rad/s multiplying and
dividing by it agree) and with beta2 < 1; each Prop. 2 condition exactly at its boundary (beta2 = 0,
beta1 = 0, rate tube = omega_max: all refused); Prop. 1's bound where the rate-gain term decides; the
tightened sets (43)-(44) on hand-made tubes (an upper tilt bound of 1, a band shrunk to one tilt, the
caps, the hover forces at the band's ends); a slow filter's L1 norms in closed form; the hover force's
precision.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from mavts_controller.lipschitz import lipschitz_L1, lipschitz_L3
from mavts_controller.so3 import exp_so3
from mavts_controller.tube import (Prop2ConditionError, TubeRadii, compute_tube, hover_force_N, second_order_l1_norms,
                                   tightened_sets, tube_analysis)
from mavts_controller.wrench_set import WrenchSet, admissible_wrench_set
from scipy import signal
from support.scopes import shared_scope

L1_REL = 2e-4  # the module's trapezoid vs scipy's impulse on a grid of its own: both ~1e-6, far below this


def _derive(a, m, ws) -> dict:
    """The tube chain of the module docstring, step by step, for airframe ``a``, model ``m`` and set ``ws``."""
    g, db = a.gains, a.disturbance_bounds
    M = np.asarray(m.M_t_kg_m2)
    T_m, dR = a.vehicle.max_thrust_N, db.attitude_tracking_delta_R
    L_F = m.n * T_m * dR
    L_tau = sum(float(np.linalg.norm(l)) for l in m.l_m) * T_m * dR
    b_t = db.b_0t_m_s2 + L_F / m.m_t_kg
    b_r = db.b_0r_rad_s2 + float(np.linalg.norm(np.linalg.inv(M), 2)) * L_tau
    w_m = a.limits.omega_max_rad_s
    L1, L3 = lipschitz_L1(M, w_m), lipschitz_L3(M, w_m)
    beta2 = g.k2 / max(np.linalg.eigvalsh(M)) - L1
    E_w = b_r / beta2
    L_R = E_w / g.k1
    theta = math.asin(L_R)
    rate = g.k1 * L_R + E_w
    M_norm = float(np.linalg.norm(M, 2))
    a_max = float(np.linalg.norm(np.linalg.inv(M), 2)) * (ws.tau_m_Nm + L3 * w_m / 2.0)
    torque = (2.0 * M_norm * 2.0 * math.sin(theta / 2.0) * (a_max + w_m**2) + M_norm * (w_m + g.k1) * rate
              + L3 * g.k1 * L_R + g.k2 * E_w)
    F_max = math.hypot(ws.F_m_h_N, ws.F_z_centre_N + ws.F_m_z_N)
    L2 = F_max / (m.m_t_kg * math.cos(theta / 2.0))
    W = b_t + L2 * L_R
    # p~'' = -(k3 p~ + k4 p~')/m_t + w on each axis: outputs p~, v~ = p~' and the force k3 p~ + k4 v~
    system = signal.StateSpace([[0.0, 1.0], [-g.k3 / m.m_t_kg, -g.k4 / m.m_t_kg]], [[0.0], [1.0]],
                               [[1.0, 0.0], [0.0, 1.0], [g.k3, g.k4]], [[0.0], [0.0], [0.0]])
    t = np.linspace(0.0, 40.0 * m.m_t_kg * 2.0 / g.k4, 20001)
    _, h = signal.impulse(system, T=t)
    gains_l1 = [float(np.trapezoid(np.abs(h[:, k]), t)) for k in range(3)]
    return {"analysis": tube_analysis(m, a, ws), "ws": ws, "airframe": a, "L_R": L_R, "theta": theta,
            "rate": rate, "torque": torque, "E_w": E_w, "W": W, "b_t": b_t, "b_r": b_r,
            "L1": L1, "L2": L2, "L3": L3, "beta1": g.k1 - E_w, "beta2": beta2,
            "psi": 1.0 - math.sqrt(1.0 - L_R**2),  # Psi = 1 - cos(theta) with sin(theta) = L_R
            "gains_l1": gains_l1,
            "position": gains_l1[0] * W, "velocity": gains_l1[1] * W, "force": gains_l1[2] * W}


@pytest.fixture(scope=shared_scope)
def derived(paper_airframe, paper_model) -> dict:
    return _derive(paper_airframe, paper_model, admissible_wrench_set(paper_model, paper_airframe))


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


# ------------------------------------------------------------------ every reported quantity, off the paper's numbers
# Close to paper_6quad's U_w [N, N m]; a literal set keeps these tests free of the support-function search.
PAPER_LIKE_SET = WrenchSet(F_m_h_N=77.0, F_m_z_N=10.9, tau_m_Nm=10.4, F_z_centre_N=94.9)


def _replace(airframe, section: str, **values):
    return dataclasses.replace(airframe, **{section: dataclasses.replace(getattr(airframe, section), **values)})


def _lam_max_and_L1(model, omega_max_rad_s: float) -> tuple[float, float]:
    M = np.asarray(model.M_t_kg_m2)
    return float(np.linalg.eigvalsh(M)[-1]), lipschitz_L1(M, omega_max_rad_s)


def _variant(case: str, a, m):
    if case == "paper":
        return a
    if case == "omega_max_2_rad_s":  # at 1 rad/s, w_m, w_m^2, w_m^3 and 1/w_m are all alike
        return _replace(a, "limits", omega_max_rad_s=2.0)
    # beta2 = 0.5 < 1 with b_r = b_0r = 0.1 rad/s^2 (Delta_R = 0: no attitude-tracking share)
    lam_max, L1 = _lam_max_and_L1(m, a.limits.omega_max_rad_s)
    a = _replace(a, "gains", k2=lam_max * (L1 + 0.5))
    return _replace(a, "disturbance_bounds", b_0r_rad_s2=0.1, attitude_tracking_delta_R=0.0)


@pytest.mark.parametrize("case", ["paper", "omega_max_2_rad_s", "beta2_half"])
def test_every_field_of_the_analysis_follows_the_chain(case: str, paper_airframe, paper_model) -> None:
    """Radii, Lipschitz constants, betas, Lyapunov level Psi = 1 - cos(theta_max), W and the filter gains
    of :class:`TubeAnalysis`, and :func:`compute_tube`'s radii, against the derivation."""
    a, m = _variant(case, paper_airframe, paper_model), paper_model
    d = _derive(a, m, PAPER_LIKE_SET)
    ta = d["analysis"]
    if case == "beta2_half":
        assert d["beta2"] == pytest.approx(0.5, rel=1e-9) and d["E_w"] == pytest.approx(0.2, rel=1e-9)
    r = ta.radii
    assert r.attitude_error == pytest.approx(d["L_R"], rel=1e-12)
    assert r.attitude_angle_rad == pytest.approx(d["theta"], rel=1e-12)
    assert r.angular_velocity_rad_s == pytest.approx(d["rate"], rel=1e-12)
    assert r.torque_Nm == pytest.approx(d["torque"], rel=1e-12)
    assert r.position_m == pytest.approx(d["position"], rel=L1_REL)
    assert r.velocity_m_s == pytest.approx(d["velocity"], rel=L1_REL)
    assert r.force_N == pytest.approx(d["force"], rel=L1_REL)
    assert ta.omega_m_rad_s == a.limits.omega_max_rad_s
    for name in ("L1", "L2", "L3", "beta1", "beta2"):
        assert getattr(ta, name) == pytest.approx(d[name], rel=1e-12), name
    assert ta.lyapunov_level == pytest.approx(d["psi"], rel=1e-9)
    assert ta.rate_error_rad_s == pytest.approx(d["E_w"], rel=1e-12)
    assert ta.translational_disturbance_m_s2 == pytest.approx(d["W"], rel=1e-12)
    assert (ta.l1_position_s2, ta.l1_velocity_s, ta.l1_force) == pytest.approx(d["gains_l1"], rel=L1_REL)
    assert compute_tube(m, a, PAPER_LIKE_SET) == r


def test_the_rate_tube_fix_holds_off_one_rad_s(paper_airframe, paper_model) -> None:
    """At omega_max = 2 rad/s the reported k2_min and b_r_max are where 2 E_w reaches omega_max:
    a hair inside passes, a hair outside fails; the message names the fix."""
    m, w_m = paper_model, 2.0
    a = _replace(_replace(paper_airframe, "limits", omega_max_rad_s=w_m), "gains", k2=7.0, k1=10.0)
    with pytest.raises(Prop2ConditionError,
                       match=r"rate tube .* must be < omega_max = 2.0 rad/s \(otherwise the tightened rate set "
                             r"is empty\); raise k2$") as error:
        tube_analysis(m, a, PAPER_LIKE_SET)
    need = error.value.needed
    lam_max, L1 = _lam_max_and_L1(m, w_m)
    db = a.disturbance_bounds
    L_tau = sum(float(np.linalg.norm(l)) for l in m.l_m) * a.vehicle.max_thrust_N * db.attitude_tracking_delta_R
    share = float(np.linalg.norm(np.linalg.inv(np.asarray(m.M_t_kg_m2)), 2)) * L_tau  # b_r - b_0r
    b_r = db.b_0r_rad_s2 + share
    assert need["k2_min"] == pytest.approx(lam_max * (2.0 * b_r / w_m + L1), rel=1e-12)
    assert need["b_r_max_rad_s2"] == pytest.approx((7.0 / lam_max - L1) * w_m / 2.0, rel=1e-12)
    inside = tube_analysis(m, _replace(a, "gains", k2=need["k2_min"] * (1.0 + 1e-9)), PAPER_LIKE_SET)
    assert inside.radii.angular_velocity_rad_s == pytest.approx(w_m, rel=1e-6)
    with pytest.raises(Prop2ConditionError, match="rate tube"):
        tube_analysis(m, _replace(a, "gains", k2=need["k2_min"] * (1.0 - 1e-9)), PAPER_LIKE_SET)
    b_0r_max = need["b_r_max_rad_s2"] - share
    assert b_0r_max > 0.0
    inside = tube_analysis(m, _replace(a, "disturbance_bounds", b_0r_rad_s2=b_0r_max * (1.0 - 1e-9)), PAPER_LIKE_SET)
    assert inside.radii.angular_velocity_rad_s == pytest.approx(w_m, rel=1e-6)
    with pytest.raises(Prop2ConditionError, match="rate tube"):
        tube_analysis(m, _replace(a, "disturbance_bounds", b_0r_rad_s2=b_0r_max * (1.0 + 1e-9)), PAPER_LIKE_SET)


# ------------------------------------------------------------------ each condition fails at its boundary
def test_beta2_exactly_zero_fails(paper_airframe, paper_model) -> None:
    """beta2 = k2/lambda_max - L1 must be > 0: k2 = lambda_max L1 itself is a named failure (not a division by 0)."""
    a, m = paper_airframe, paper_model
    lam_max, L1 = _lam_max_and_L1(m, a.limits.omega_max_rad_s)
    k2 = lam_max * L1
    assert k2 / lam_max - L1 == 0.0  # the boundary itself, not a neighbour
    with pytest.raises(Prop2ConditionError) as error:
        tube_analysis(m, _replace(a, "gains", k2=k2), PAPER_LIKE_SET)
    assert (error.value.condition, error.value.value) == ("beta2", 0.0)


def test_beta1_exactly_zero_fails(paper_airframe, paper_model) -> None:
    """beta1 = k1 - E_w must be > 0 (L_R < 1): k1 = E_w, which gives L_R = 1, is a named failure."""
    a, m = paper_airframe, paper_model
    e_w = tube_analysis(m, a, PAPER_LIKE_SET).rate_error_rad_s  # E_w = b_r / beta2 does not depend on k1
    assert 2.0 * e_w < a.limits.omega_max_rad_s  # the rate tube alone would not object
    with pytest.raises(Prop2ConditionError) as error:
        tube_analysis(m, _replace(a, "gains", k1=e_w), PAPER_LIKE_SET)
    assert (error.value.condition, error.value.value) == ("beta1", 0.0)


def test_a_rate_tube_exactly_omega_max_fails(paper_airframe, paper_model) -> None:
    """2 E_w < omega_max is strict: with k1 = 2 (exact products) the b_0r at which the rate tube first
    reaches omega_max = 1 rad/s, found by bisection on floats, gives exactly omega_max and is refused."""
    m = paper_model
    a = _replace(paper_airframe, "gains", k1=2.0)
    w_m = a.limits.omega_max_rad_s

    def rate_tube(b_0r: float) -> float:
        try:
            return tube_analysis(m, _replace(a, "disturbance_bounds", b_0r_rad_s2=b_0r),
                                 PAPER_LIKE_SET).radii.angular_velocity_rad_s
        except Prop2ConditionError as error:
            assert error.condition == "rate_tube"
            return error.value

    ta = tube_analysis(m, a, PAPER_LIKE_SET)
    guess = 0.5 * w_m * ta.beta2 - (ta.disturbance.b_r_rad_s2 - a.disturbance_bounds.b_0r_rad_s2)
    lo, hi = guess * (1.0 - 1e-12), guess * (1.0 + 1e-12)
    assert rate_tube(lo) < w_m <= rate_tube(hi)
    while math.nextafter(lo, math.inf) < hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if rate_tube(mid) >= w_m else (mid, hi)
    assert rate_tube(hi) == w_m  # the boundary itself
    with pytest.raises(Prop2ConditionError, match="rate tube") as error:
        tube_analysis(m, _replace(a, "disturbance_bounds", b_0r_rad_s2=hi), PAPER_LIKE_SET)
    assert error.value.margin == 0.0


# ------------------------------------------------------------------ tightened sets on hand-made tubes
def _tube(theta_rad: float = 0.0, rate_rad_s: float = 0.1, force_N: float = 0.0, torque_Nm: float = 0.0) -> TubeRadii:
    return TubeRadii(attitude_error=math.sin(theta_rad), attitude_angle_rad=theta_rad,
                     angular_velocity_rad_s=rate_rad_s, position_m=0.2, velocity_m_s=0.5, force_N=force_N,
                     torque_Nm=torque_Nm)


def _weight_N(a) -> float:
    return (a.load.mass_kg + a.n * a.vehicle.mass_kg) * a.gravity_m_s2


def _ample_set(a) -> WrenchSet:
    """Holds the load still at any tilt with e3^T R0 e3 in [0, 1]: radii and centre m_t g."""
    mg = _weight_N(a)
    return WrenchSet(F_m_h_N=mg, F_m_z_N=mg, tau_m_Nm=10.0, F_z_centre_N=mg)


@pytest.mark.parametrize("tilt_cos_min, theta_rad, literal_empty", [
    (0.8, 0.05, False),  # band [0.8 + 2 sin(0.025), 1]
    (0.95, 0.2, True),  # 0.95 + 2 sin(0.1) > 1: each side shrunk by a fraction of the half-width instead
])
def test_an_upper_tilt_bound_of_one_is_not_tightened(paper_airframe, tilt_cos_min: float, theta_rad: float,
                                                     literal_empty: bool) -> None:
    """e3^T R e3 <= 1 always holds: with tilt_cos_max = 1 the band's top stays 1, literal band or not."""
    a = _replace(paper_airframe, "limits", tilt_cos_min=tilt_cos_min, tilt_cos_max=1.0)
    sets = tightened_sets(a, _ample_set(a), _tube(theta_rad))
    margin = 2.0 * math.sin(theta_rad / 2.0)
    if literal_empty:
        lo = tilt_cos_min + a.tightening.tilt_margin_fraction * 0.5 * (1.0 - tilt_cos_min)
    else:
        lo = tilt_cos_min + margin
    assert sets.tilt_band_literal_empty is literal_empty
    assert sets.tilt_cos_band == pytest.approx((lo, 1.0), rel=1e-12)
    assert sets.tilt_cos_band[1] == 1.0


def test_a_band_shrunk_to_a_single_tilt_is_not_empty(paper_airframe) -> None:
    """min + margin == 1 == max: the band [1, 1] (level only) is the literal tightening, not an empty one."""
    margin = 2.0 * math.sin(0.3)  # theta_max = 0.6 rad; 1 - margin is exact (Sterbenz), so min + margin == 1
    a = _replace(paper_airframe, "limits", tilt_cos_min=1.0 - margin, tilt_cos_max=1.0)
    assert a.limits.tilt_cos_min + margin == 1.0
    sets = tightened_sets(a, _ample_set(a), _tube(0.6))
    assert sets.tilt_band_literal_empty is False
    assert sets.tilt_cos_band == (1.0, 1.0)


def test_a_rate_tube_equal_to_omega_max_leaves_no_rate_set(paper_airframe) -> None:
    """omega_bar = omega_max - rate tube must be > 0; 0 is refused with the value named."""
    a = paper_airframe
    with pytest.raises(ValueError, match=r"^tightened rate bound omega_max - rate tube = 0 rad/s must be > 0$"):
        tightened_sets(a, _ample_set(a), _tube(rate_rad_s=a.limits.omega_max_rad_s))


@pytest.mark.parametrize("force_N, torque_Nm, complete", [
    (1.0, 0.5, True),  # both below their caps (4 N, 0.5 tau_m = 5 N m)
    (1.0, 100.0, False),  # the torque cap is hit
    (100.0, 0.5, False),  # the force cap is hit
])
def test_the_nominal_set_is_the_set_shrunk_by_the_capped_tube(paper_airframe, force_N: float, torque_Nm: float,
                                                              complete: bool) -> None:
    """S5 ⊖ B(dF) x S7 ⊖ B(dtau) with dF = min(Delta_F, cap), dtau = min(Delta_tau, fraction tau_m); complete
    only when neither cap is hit."""
    a = paper_airframe
    ws = _ample_set(a)
    sets = tightened_sets(a, ws, _tube(0.01, force_N=force_N, torque_Nm=torque_Nm))
    dF = min(force_N, a.tightening.force_cap_N)
    dtau = min(torque_Nm, a.tightening.torque_cap_fraction * ws.tau_m_Nm)
    expected = WrenchSet(F_m_h_N=ws.F_m_h_N - dF, F_m_z_N=ws.F_m_z_N - dF, tau_m_Nm=ws.tau_m_Nm - dtau,
                         F_z_centre_N=ws.F_z_centre_N)
    assert sets.nominal_wrench_set == expected
    assert (sets.F_bar_m_h_N, sets.F_bar_m_z_N, sets.tau_bar_m_Nm, sets.F_z_centre_N) == (
        expected.F_m_h_N, expected.F_m_z_N, expected.tau_m_Nm, expected.F_z_centre_N)
    assert (sets.force_tightening_N, sets.torque_tightening_Nm) == (dF, dtau)
    assert sets.input_tightening_complete is complete


HOLD_FIX = "lower tightening.force_cap_N or raise wrench_set.force_margin_N"


def test_the_nominal_set_must_hold_the_load_at_both_band_ends(paper_airframe) -> None:
    """Band [0.6, 0.85] (no tube: margin 0): hovering needs F_h >= m_t g sin(acos 0.6) = 0.8 m_t g and
    |F_z + F_z_centre| up to |F_z_centre - 0.85 m_t g|; exactly that much is enough, one ulp less is refused."""
    a = _replace(paper_airframe, "limits", tilt_cos_min=0.6, tilt_cos_max=0.85)
    mg = _weight_N(a)
    centre = 0.7 * mg
    need_h = mg * 0.8  # sqrt(1 - 0.6^2) = 0.8 exactly in binary64
    need_z = abs(centre - mg * 0.85)  # the top end is the farther one from the centre
    assert need_z > abs(centre - mg * 0.6)
    tube = _tube(0.0)
    sets = tightened_sets(a, WrenchSet(need_h, need_z, 10.0, centre), tube)
    assert sets.tilt_cos_band == (0.6, 0.85)
    assert (sets.F_bar_m_h_N, sets.F_bar_m_z_N) == (need_h, need_z)
    for F_h, F_z in ((math.nextafter(need_h, 0.0), need_z), (need_h, math.nextafter(need_z, 0.0))):
        with pytest.raises(ValueError, match=r"cannot hold the load in the tilt band \[0\.6, 0\.85\].*; "
                                             + HOLD_FIX.replace(".", r"\.") + "$"):
            tightened_sets(a, WrenchSet(F_h, F_z, 10.0, centre), tube)


# ------------------------------------------------------------------ smaller pieces
def test_l1_norms_of_a_slow_overdamped_filter(paper_airframe) -> None:
    """Poles -1e-3 and -1.5e-3 1/s (m_t = 1000 kg, k3 = 1.5e-3 N/m, k4 = 2.5 N s/m): distinct roots, so
    h_p = (e^{l1 t} - e^{l2 t})/(l1 - l2) >= 0 gives |h_p|_1 = 1/(l1 l2), and h_v = h_p' changes sign once,
    at t* = ln(l2/l1)/(l1 - l2), so |h_v|_1 = 2 h_p(t*)."""
    l1, l2 = -1e-3, -1.5e-3
    n_p, n_v, _ = second_order_l1_norms(1000.0 * l1 * l2, -1000.0 * (l1 + l2), 1000.0)
    t_star = math.log(l2 / l1) / (l1 - l2)
    h_p_max = (math.exp(l1 * t_star) - math.exp(l2 * t_star)) / (l1 - l2)
    assert n_p == pytest.approx(1.0 / (l1 * l2), rel=1e-4)
    assert n_v == pytest.approx(2.0 * h_p_max, rel=1e-4)


def test_hover_force_is_double_precision_for_a_single_precision_rotation() -> None:
    """F = -m_t g R0^T e3 [N; {F_c}] is returned in float64 even when R0 comes as float32."""
    R = exp_so3(np.array([0.3, -0.2, 0.1])).astype(np.float32)
    weight_N = 115.03206
    F = hover_force_N(R, weight_N)
    assert F.dtype == np.float64
    np.testing.assert_array_equal(F, -weight_N * R.astype(np.float64).T @ np.array([0.0, 0.0, 1.0]))
    assert float(np.linalg.norm(F)) == pytest.approx(weight_N, rel=1e-6)


@pytest.mark.parametrize("eps, finite", [(0.1, True), (0.9, False)])
def test_prop1_bound_when_the_rate_gain_term_decides(eps: float, finite: bool) -> None:
    """k_i2 = 0.75: 1/(2 k_i2 - 1) = 2 exceeds 1/(k_i1 - 1/2) and delta/(gamma1 (2 delta - 1)) for delta >= 2/3,
    and with kappa1 = 1e-9 the delta share of C1 is negligible, so c* = 2 * 3 k_t eps b_a and Delta_R = sqrt(2 c*)
    -- if c* <= 1 (eps = 0.1: c* = 0.167), else none (eps = 0.9: c* = 1.50)."""
    from mavts_controller.tube import prop1_attitude_bound
    gains = (5.0, 0.75, eps, 1e-9, 1.0, 1.0)
    c_star = 2.0 * 3.0 * K_T_LEMMA2 * eps * 1.0
    got = prop1_attitude_bound(_airframe(*gains))
    if finite:
        assert got == pytest.approx(math.sqrt(2.0 * c_star), rel=1e-6)
        assert got == pytest.approx(prop1_reference(*gains), rel=1e-6)
    else:
        assert 1.0 < c_star <= 2.0
        assert got == math.inf and prop1_reference(*gains) == math.inf

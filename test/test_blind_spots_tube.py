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

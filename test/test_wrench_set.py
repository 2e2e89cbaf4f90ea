"""Lemma 1 (14)-(17): our member of the U_w family, containment in the reachable set."""
import math

import numpy as np
import pytest
from mavts_controller.airframe import AIRFRAME_NAMES, build_system_model, load_airframe
from mavts_controller.allocation import Allocator, thrust_set_violation
from mavts_controller.so3 import exp_so3
from mavts_controller.tube import hover_force_N
from mavts_controller.wrench_set import (TAU_SAFETY, WrenchSet, admissible_wrench_set, max_torque_radius,
                                         paper_wrench_set, reachable_support)
from scipy.optimize import minimize
from support.scopes import shared_scope

SEED = 17


@pytest.fixture(scope=shared_scope, params=AIRFRAME_NAMES)
def setup(request):
    a = load_airframe(request.param)
    m = build_system_model(a)
    return a, m, admissible_wrench_set(m, a)


def _boundary_samples(ws, rng, n):
    """Wrenches on and near the boundary of S5 x S7 (rim, faces, sphere)."""
    out = []
    for k in range(n):
        ang = rng.uniform(0, 2 * np.pi)
        kind = k % 3
        rh = ws.F_m_h_N * (1.0 if kind == 0 else math.sqrt(rng.uniform()))
        fz = -ws.F_z_centre_N + ws.F_m_z_N * (rng.choice([-1.0, 1.0]) if kind == 1 else rng.uniform(-1, 1))
        F = np.array([rh * math.cos(ang), rh * math.sin(ang), fz])
        tau = rng.normal(size=3)
        tau *= ws.tau_m_Nm * (1.0 if kind != 2 else rng.uniform()) / np.linalg.norm(tau)
        out.append((F, tau))
    return out


def test_every_wrench_in_Uw_allocates_inside_UT(setup):
    a, m, ws = setup
    alloc = Allocator(m, a)
    rng = np.random.default_rng(SEED)
    worst_residual, worst_violation = 0.0, -np.inf
    for F, tau in _boundary_samples(ws, rng, 1500):
        assert ws.contains(F, tau, tol=1e-9)
        r = alloc.allocate(F, tau)
        assert r.feasible, (F, tau, r.residual)
        worst_residual = max(worst_residual, float(np.linalg.norm(r.residual)))
        worst_violation = max(worst_violation, thrust_set_violation(r.thrust_vectors_N, a))
    assert worst_residual <= 1e-6
    assert worst_violation <= 1e-9


def test_torque_radius_is_nearly_tight(setup):
    """Inflating tau 5 % beyond the supremum makes the support test fail somewhere; ours keeps it > 0."""
    a, m, ws = setup
    tau_sup = ws.tau_m_Nm / TAU_SAFETY

    def margin(c, tau_m):
        c = np.atleast_2d(c) / np.linalg.norm(c)
        h_U = (ws.F_m_h_N * np.hypot(c[:, 0], c[:, 1]) + ws.F_m_z_N * np.abs(c[:, 2])
               - ws.F_z_centre_N * c[:, 2] + tau_m * np.linalg.norm(c[:, 3:], axis=1))
        return reachable_support(c, m, a) - h_U

    rng = np.random.default_rng(SEED)
    C = rng.normal(size=(20000, 6))
    C /= np.linalg.norm(C, axis=1, keepdims=True)
    base = margin(C, ws.tau_m_Nm)
    assert base.min() > 0.0
    start = C[np.argsort(margin(C, 1.05 * tau_sup) / np.linalg.norm(C[:, 3:], axis=1))[:4]]
    found = min(minimize(lambda c: float(margin(c, 1.05 * tau_sup)[0]), c0, method="Nelder-Mead",
                         options={"maxiter": 1500}).fun for c0 in start)
    assert found < 0.0


def test_hover_band_with_margin_is_inside_S5(setup):
    a, m, ws = setup
    d = a.wrench_set
    rng = np.random.default_rng(SEED)
    for _ in range(300):
        c = rng.uniform(d.hover_tilt_cos_min, d.hover_tilt_cos_max)
        axis_angle = rng.uniform(0, 2 * np.pi)
        R0 = exp_so3(rng.uniform(-np.pi, np.pi) * np.array([0, 0, 1.0])) @ exp_so3(
            math.acos(c) * np.array([math.cos(axis_angle), math.sin(axis_angle), 0.0]))
        F = hover_force_N(R0, m.weight_N)
        assert np.isclose(-F[2], m.weight_N * R0[2, 2])
        u = rng.normal(size=3)
        F_grown = F + d.force_margin_N * u / np.linalg.norm(u)
        assert ws.contains(F_grown, np.zeros(3), tol=1e-9)


def test_paper_set_cannot_hold_the_tilted_load(paper_airframe, paper_model):
    """PAPER-NOTES 2: with S5 = 35 N the hover force of the band (~69 N lateral) is outside."""
    a, m = paper_airframe, paper_model
    paper = paper_wrench_set(m)
    R0 = exp_so3(math.acos(0.8) * np.array([1.0, 0.0, 0.0]))
    assert not paper.contains(hover_force_N(R0, m.weight_N), np.zeros(3))
    assert math.hypot(*hover_force_N(R0, m.weight_N)[:2]) == pytest.approx(0.6 * m.weight_N)
    # The paper's force cylinder itself is reachable; its torque ball is a bit larger than ours allows.
    tau_sup = max_torque_radius(m, a, 35.0, 42.0, m.weight_N)
    assert 13.0 < tau_sup < 15.2


def test_unreachable_force_cylinder_raises(paper_airframe, paper_model):
    a, m = paper_airframe, paper_model
    with pytest.raises(ValueError, match=r"not reachable inside U_T .*bound >= 0"):
        max_torque_radius(m, a, 120.0, 30.0, m.weight_N)


def test_set_helpers():
    ws = WrenchSet(10.0, 5.0, 2.0, 100.0)
    assert ws.contains([6, 8, -100], [0, 0, 2])
    assert not ws.contains([6, 8.1, -100], [0, 0, 0])
    assert not ws.contains([0, 0, -94.9], [0, 0, 0])
    g = ws.constraint_values(np.array([6.0, 8.0, -104.0]), np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(g, [0.0, 16.0 - 25.0, 1.0 - 4.0])
    s = ws.shrunk(3.0, 1.0)
    assert (s.F_m_h_N, s.F_m_z_N, s.tau_m_Nm, s.F_z_centre_N) == (7.0, 2.0, 1.0, 100.0)
    with pytest.raises(ValueError, match="tau_m_Nm must be finite and >= 0"):
        WrenchSet(1.0, 1.0, -1.0, 0.0)

"""The terminal sets' sizing and the wrench projection, checked value by value.

``test_terminal`` shows the sets are invariant and their inputs admissible; a level that is too
small, or a projection that moves a wrench it should leave alone, passes those. Here each number
is recomputed from the formulas of ``mavts_controller.terminal``'s notes (docs/model_and_sets.md,
"Terminal sets"), written out independently, and each branch of the projection onto
Ū = S̄5 × S̄7 (44) is taken once with a known answer.
"""
from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
from mavts_controller.airframe import Gains, build_system_model, load_airframe
from mavts_controller.mpc import model as nm
from mavts_controller.mpc.terminal import saturate_wrench, terminal_values, terminal_wrench
from mavts_controller.mpc.types import MpcConstraints, MpcWeights, NominalModel
from mavts_controller.so3 import exp_so3
from mavts_controller.tube import compute_tube, tightened_sets
from mavts_controller.wrench_set import admissible_wrench_set

from mavts_controller import terminal as term

GAINS = Gains(k1=1.0, k2=1.0, k3=1.0, k4=1.0, k6=2.0, k7=3.0, k8=1.5, k9=2.5, h11=0.5, h21=1.0, h22=2.0,
              q11=1.0, q12=1.0, q21=1.0, q22=1.0, r1=1.0, r2=1.0)
M_T = np.diag([2.0, 3.0, 5.0])  # kg m^2: |M| = 5, c2 = (5 - 2) / 2


def torque_and_rate_bound(eps: float, g: Gains) -> tuple[float, float]:
    """|tau| and |omega| bounds on {V_r <= eps} from the module notes, for M_T."""
    e_max = math.sqrt(eps * (2.0 - eps)) if eps <= 1.0 else 1.0
    omega_e = math.sqrt(2.0 * eps / g.h11)
    w = omega_e + g.k6 * e_max
    return 5.0 * (g.k7 * omega_e + g.k6 * w) + 1.5 * w ** 2, w


# ------------------------------------------------------------------ gain conditions
def test_the_gain_conditions_hold_strictly_and_name_what_fails() -> None:
    term.check_terminal_gains(GAINS)  # 4*2*3*0.5 = 12 > 1; 4*1.5*2.5*2 = 30 > 1
    at_rot_limit = dataclasses.replace(GAINS, k6=1.0, k7=0.5, h11=0.5)  # 4 k6 k7 h11 = 1 exactly
    with pytest.raises(ValueError, match=r"Prop\. 3 condition 4 k6 k7 h11 = 1 must be > 1"):
        term.check_terminal_gains(at_rot_limit)
    term.check_terminal_gains(dataclasses.replace(at_rot_limit, k7=0.5001))
    at_trans_limit = dataclasses.replace(GAINS, k8=1.0, k9=0.5, h22=0.5)  # 4 k8 k9 h22 = 1 = h21
    with pytest.raises(ValueError, match=r"Prop\. 4 condition 4 k8 k9 h22 = 1 must be > h21 = 1\.0"):
        term.check_terminal_gains(at_trans_limit)
    term.check_terminal_gains(dataclasses.replace(at_trans_limit, h21=0.999))


def test_the_gyroscopic_constant_is_half_the_eigenvalue_spread() -> None:
    rotation = np.linalg.qr(np.random.default_rng(7).normal(size=(3, 3)))[0]
    assert term.gyroscopic_constant(rotation @ M_T @ rotation.T) == pytest.approx(1.5, rel=1e-12)


# ------------------------------------------------------------------ rotational level
@pytest.mark.parametrize("eps", [0.01, 0.3, 1.0, 1.5])
def test_the_rotational_bounds_are_the_notes_formulas(eps: float) -> None:
    expected = torque_and_rate_bound(eps, GAINS)
    assert term._rot_bounds(eps, 5.0, 1.5, GAINS) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("tau_m, omega_max", [(40.0, 100.0), (40.0, 1.2), (1000.0, 2.0)])
def test_the_rotational_level_is_the_largest_admissible_one(tau_m: float, omega_max: float) -> None:
    eps = term.rotational_level(M_T, GAINS, tau_m, omega_max)

    def admissible(level: float) -> bool:
        torque, rate = torque_and_rate_bound(level, GAINS)
        return torque <= tau_m and rate <= omega_max

    assert 0.0 < eps <= term.PSI_MAX and admissible(eps)
    if eps < term.PSI_MAX:
        assert not admissible(eps * (1.0 + 1e-9) + 1e-12), "a larger level is admissible too"


def test_a_rotational_level_admissible_everywhere_is_the_whole_of_so3() -> None:
    torque, rate = torque_and_rate_bound(term.PSI_MAX, GAINS)
    assert term.rotational_level(M_T, GAINS, torque, rate) == term.PSI_MAX
    assert term.rotational_level(M_T, GAINS, torque * (1.0 - 1e-9), rate) < term.PSI_MAX


def test_an_empty_rotational_set_is_refused() -> None:
    with pytest.raises(ValueError, match=r"Omega_r is empty: tau_bar_m = 0\.0 N m"):
        term.rotational_level(M_T, GAINS, 0.0, 1.0)
    with pytest.raises(ValueError, match="Prop. 3"):
        term.rotational_level(M_T, dataclasses.replace(GAINS, k6=1.0, k7=0.5, h11=0.5), 40.0, 1.0)


# ------------------------------------------------------------------ translational level
def translational_expected(m: float, grav: float, g: Gains, f_h: float, f_z: float, centre: float,
                           lo: float, hi: float) -> float:
    K = math.sqrt((g.k8 + g.k9) ** 2 / g.h22 + g.k8 ** 4 / g.h21)
    lateral = f_h - m * grav * math.sqrt(1.0 - lo ** 2)
    vertical = f_z - max(abs(centre - m * grav * lo), abs(centre - m * grav * hi))
    return min(lateral, vertical) / (math.sqrt(2.0) * m * K)


@pytest.mark.parametrize("f_h, f_z, centre, lo, hi", [
    (100.0, 10.0, 80.0, 0.8, 0.85),  # vertical room decides, at the band's upper end (|80 - 83.4|)
    (60.0, 30.0, 80.0, 0.8, 0.85),   # lateral room decides (60 - 58.9)
    (40.0, 10.0, 97.0, 0.95, 1.0),   # vertical room decides at the band's lower end (|97 - 93.2|)
])
def test_the_translational_level_is_the_notes_formula(f_h: float, f_z: float, centre: float, lo: float,
                                                      hi: float) -> None:
    m, grav = 10.0, 9.81
    got = term.translational_level(m, grav, GAINS, f_h, f_z, centre, lo, hi)
    assert got == pytest.approx(translational_expected(m, grav, GAINS, f_h, f_z, centre, lo, hi), rel=1e-12)


def test_an_empty_translational_set_names_its_room() -> None:
    with pytest.raises(ValueError, match=r"Omega_t is empty: force room -\d"):
        term.translational_level(10.0, 9.81, GAINS, 10.0, 60.0, 80.0, 0.8, 0.85)  # lateral 10 - 58.9 < 0
    with pytest.raises(ValueError, match="Prop. 4"):
        term.translational_level(10.0, 9.81, dataclasses.replace(GAINS, k8=1.0, k9=0.5, h22=0.5),
                                 60.0, 60.0, 80.0, 0.8, 0.85)


def test_the_levels_use_the_overriding_weights_and_the_whole_band() -> None:
    airframe = load_airframe("paper_6quad")
    model = build_system_model(airframe)
    wrench_set = admissible_wrench_set(model, airframe)
    tight = tightened_sets(airframe, wrench_set, compute_tube(model, airframe, wrench_set))
    weights = SimpleNamespace(k6=airframe.gains.k6 * 1.5, k8=airframe.gains.k8 * 1.5)
    g = dataclasses.replace(airframe.gains, k6=weights.k6, k8=weights.k8)
    eps_r, eps_t = term.terminal_levels(model, airframe, wrench_set, None, tight, weights)
    assert eps_r == term.rotational_level(np.asarray(model.M_t_kg_m2), g, tight.tau_bar_m_Nm,
                                          tight.omega_bar_max_rad_s)
    lo, hi = airframe.limits.tilt_cos_min, airframe.limits.tilt_cos_max
    assert (lo, hi) != tuple(tight.tilt_cos_band), "the whole band and the tightened one must differ"
    assert eps_t == pytest.approx(translational_expected(model.m_t_kg, model.gravity_m_s2, g, tight.F_bar_m_h_N,
                                                         tight.F_bar_m_z_N, tight.F_z_centre_N, lo, hi), rel=1e-12)
    assert term.terminal_levels(model, airframe, wrench_set, None, tight)[1] != pytest.approx(eps_t)


# ------------------------------------------------------------------ projection onto U_bar (44)
CONSTRAINTS = MpcConstraints(tilt_cos_min=0.8, tilt_cos_max=0.85, omega_max_rad_s=1.0,
                             force_h_centre_N=np.array([3.0, -4.0]), force_h_radius_N=10.0,
                             force_z_min_N=-100.0, force_z_max_N=-80.0, torque_max_Nm=2.0, eps_r=0.1, eps_t=0.1)


@pytest.mark.parametrize("u, expected", [
    ([4.0, -3.0, -90.0, 0.5, 0.5, 0.5], [4.0, -3.0, -90.0, 0.5, 0.5, 0.5]),        # inside: unchanged
    ([3.0 + 30.0, -4.0 + 40.0, -90.0, 0.0, 0.0, 0.0], [9.0, 4.0, -90.0, 0.0, 0.0, 0.0]),  # disc about its centre
    ([3.0, -4.0, -120.0, 0.0, 0.0, 0.0], [3.0, -4.0, -100.0, 0.0, 0.0, 0.0]),      # F_z below its interval
    ([3.0, -4.0, -50.0, 0.0, 0.0, 0.0], [3.0, -4.0, -80.0, 0.0, 0.0, 0.0]),        # F_z above it
    ([3.0, -4.0, -90.0, 0.0, 3.0, 4.0], [3.0, -4.0, -90.0, 0.0, 1.2, 1.6]),        # torque ball
    ([3.0, -4.0, -90.0, 2.0, 0.0, 0.0], [3.0, -4.0, -90.0, 2.0, 0.0, 0.0]),        # on the ball: unchanged
])
def test_each_factor_is_projected_on_its_own(u: list[float], expected: list[float]) -> None:
    given = np.array(u)
    out = saturate_wrench(given, CONSTRAINTS)
    np.testing.assert_allclose(out, expected, rtol=0.0, atol=1e-12)
    assert out.shape == (6,) and out.dtype == float
    np.testing.assert_array_equal(given, u)  # the caller's array is not written


def test_a_wrench_on_the_rim_of_the_disc_is_returned_bit_for_bit() -> None:
    """The projection is the identity on Ū, its boundary included: a point of the disc's rim is not rebuilt.

    The rim goes through (25.4, 3.8) N about the centre (5, -47.2) N; rebuilding that point as
    centre + (point - centre) rounds F̄y by one unit in the last place.
    """
    centre, point = np.array([5.0, -47.2]), np.array([25.4, 3.8])
    assert (centre + (point - centre) != point).any(), "this rim point is not rebuilt exactly"
    rim = dataclasses.replace(CONSTRAINTS, force_h_centre_N=centre,
                              force_h_radius_N=float(np.linalg.norm(point - centre)))
    u = np.array([25.4, 3.8, -90.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(saturate_wrench(u, rim), u)


@pytest.mark.parametrize("u", [
    [33, 36, -120, 6, 0, 8],                          # integers (a literal wrench)
    np.array([[33.0, 36.0, -120.0, 6.0, 0.0, 8.0]]),  # a (1, 6) row
    np.array([33.0, 36.0, -120.0, 6.0, 0.0, 8.0]).reshape(6, 1),  # a (6, 1) column (CasADi's DM.full())
])
def test_any_six_numbers_are_projected_as_a_float_six_vector(u: object) -> None:
    """Disc |(30, 40)| = 50 N -> 10 N about (3, -4); F_z -120 -> -100 N; torque (6, 0, 8) N m, |.| = 10 -> 2.

    The torque's x component is scaled with the others (the ball is about all three axes).
    """
    out = saturate_wrench(u, CONSTRAINTS)
    assert out.shape == (6,) and out.dtype == np.float64
    np.testing.assert_allclose(out, [9.0, 4.0, -100.0, 1.2, 0.0, 1.6], rtol=0.0, atol=1e-12)


# ------------------------------------------------------------------ terminal values and laws, off the origin
WEIGHTS = MpcWeights(q11=1.0, q12=1.0, r1=1.0, q21=1.0, q22=1.0, r2=1.0, h11=0.5, h21=0.7, h22=1.3,
                     k6=2.0, k7=3.0, k8=1.5, k9=2.5)
GOAL_P_M = np.array([1.0, -2.0, 3.0])
GOAL_R = exp_so3([0.3, -0.2, 0.5])


def test_the_terminal_values_are_props_3_4_about_a_goal_off_the_origin() -> None:
    """R = R_d exp(θ ê3): ½tr(I - R_dᵀR) = 1 - cos θ and e_R = sin θ e3 (Lee's sign), so
    V_r = 1 - cos θ + ½h11|ω + k6 sin θ e3|²; V_t = ½(h21|p_e|² + h22|v + k8 p_e|²), p_e = p - p_d."""
    theta = 0.4
    w = np.array([0.3, -0.4, 0.1])
    p_e, v = np.array([0.2, -0.1, 0.3]), np.array([-0.5, 0.2, 0.4])
    x = nm.pack_state(GOAL_P_M + p_e, GOAL_R @ exp_so3([0.0, 0.0, theta]), v, w)
    V_r, V_t = terminal_values(x, GOAL_P_M, GOAL_R, WEIGHTS)
    w_e = w + 2.0 * math.sin(theta) * np.array([0.0, 0.0, 1.0])
    assert V_r == pytest.approx(1.0 - math.cos(theta) + 0.5 * 0.5 * float(w_e @ w_e), rel=1e-12)
    assert V_t == pytest.approx(0.5 * (0.7 * float(p_e @ p_e) + 1.3 * float((v + 1.5 * p_e) @ (v + 1.5 * p_e))),
                                rel=1e-12)


def test_the_translational_law_pulls_towards_a_goal_off_the_origin() -> None:
    """At rest, level (R = R_d = I), p = p_d + p_e: (52) gives F = -k9 k8 m p_e - m g e3 and (48) τ = 0."""
    model = NominalModel(10.0, np.diag([2.0, 3.0, 5.0]), 9.81)
    p_e = np.array([0.2, -0.1, 0.3])
    x = nm.pack_state(GOAL_P_M + p_e, np.eye(3), np.zeros(3), np.zeros(3))
    u = terminal_wrench(x, GOAL_P_M, np.eye(3), WEIGHTS, model)
    np.testing.assert_allclose(u[:3], -2.5 * 1.5 * 10.0 * p_e - np.array([0.0, 0.0, 98.1]), rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(u[3:], 0.0, atol=1e-12)


# ------------------------------------------------------------------ more of the sizing
def test_the_gain_conditions_print_their_products() -> None:
    """4 k6 k7 h11 = 4 * 0.5 * 1 * 0.5 = 1 and 4 k8 k9 h22 = 4 * 0.5 * 1 * 0.5 = 1 (= h21) are printed as 1."""
    with pytest.raises(ValueError, match=r"Prop\. 3 condition 4 k6 k7 h11 = 1 must be > 1"):
        term.check_terminal_gains(dataclasses.replace(GAINS, k6=0.5, k7=1.0, h11=0.5))
    with pytest.raises(ValueError, match=r"Prop\. 4 condition 4 k8 k9 h22 = 1 must be > h21 = 1\.0"):
        term.check_terminal_gains(dataclasses.replace(GAINS, k8=0.5, k9=1.0, h22=0.5))


def test_a_translational_room_of_zero_is_refused_and_half_a_newton_is_not() -> None:
    """m g = 100 N, band [0.8, 0.85], F_z centre 80 N: the vertical room is F̄_m,z - |80 - 85| N."""
    with pytest.raises(ValueError, match=r"Omega_t is empty: force room 0 N"):
        term.translational_level(10.0, 10.0, GAINS, 100.0, 5.0, 80.0, 0.8, 0.85)
    K = math.sqrt((1.5 + 2.5) ** 2 / 2.0 + 1.5 ** 4 / 1.0)
    assert term.translational_level(10.0, 10.0, GAINS, 100.0, 5.5, 80.0, 0.8, 0.85) == pytest.approx(
        0.5 / (math.sqrt(2.0) * 10.0 * K), rel=1e-12)


@pytest.mark.parametrize("h21", [0.5, 1.0, 4.0])
def test_the_translational_level_is_reached_by_the_worst_state(h21: float) -> None:
    """On V_t = eps_t², the commanded acceleration a = -(k8 + k9) v_e + k8² p_e is largest (Cauchy-Schwarz)
    at p_e = s k8²/h21 u, v_e = -s (k8 + k9)/h22 u with s = sqrt(2) eps_t / K; there m|a| equals the force room."""
    g = dataclasses.replace(GAINS, h21=h21)
    m, grav, f_h, f_z, centre, lo, hi = 10.0, 9.81, 60.0, 30.0, 80.0, 0.8, 0.85
    room = min(f_h - m * grav * 0.6, f_z - max(abs(centre - m * grav * lo), abs(centre - m * grav * hi)))
    eps_t = term.translational_level(m, grav, g, f_h, f_z, centre, lo, hi)
    K = math.sqrt((g.k8 + g.k9) ** 2 / g.h22 + g.k8 ** 4 / g.h21)
    s = math.sqrt(2.0) * eps_t / K
    u = np.array([0.6, 0.0, 0.8])
    p_e, v_e = s * g.k8 ** 2 / g.h21 * u, -s * (g.k8 + g.k9) / g.h22 * u
    assert 0.5 * (g.h21 * p_e @ p_e + g.h22 * v_e @ v_e) == pytest.approx(eps_t ** 2, rel=1e-12)
    a = -(g.k8 + g.k9) * v_e + g.k8 ** 2 * p_e
    assert m * float(np.linalg.norm(a)) == pytest.approx(room, rel=1e-12)


@pytest.mark.parametrize("name", ["k7", "k9", "h11", "h21", "h22"])
def test_each_gain_of_the_sets_is_taken_from_the_weights(name: str) -> None:
    """Scaling one of k7, k9, h11, h21, h22 in the NMPC's weights moves (eps_r, eps_t) as the formulas say."""
    airframe = load_airframe("paper_6quad")
    model = build_system_model(airframe)
    tight = SimpleNamespace(tau_bar_m_Nm=2.0, omega_bar_max_rad_s=100.0, F_bar_m_h_N=73.0, F_bar_m_z_N=6.9,
                            F_z_centre_N=94.9)  # a torque-bound Omega_r
    weights = SimpleNamespace(**{name: 1.25 * getattr(airframe.gains, name)})
    g = dataclasses.replace(airframe.gains, **vars(weights))
    lo, hi = airframe.limits.tilt_cos_min, airframe.limits.tilt_cos_max
    expected = (term.rotational_level(np.asarray(model.M_t_kg_m2), g, 2.0, 100.0),
                translational_expected(model.m_t_kg, model.gravity_m_s2, g, 73.0, 6.9, 94.9, lo, hi))
    got = term.terminal_levels(model, airframe, None, None, tight, weights)
    assert got == pytest.approx(expected, rel=1e-12)
    assert got != pytest.approx(term.terminal_levels(model, airframe, None, None, tight), rel=1e-6)

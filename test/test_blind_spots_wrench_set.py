"""wrench_set.py at the level of single values: closed forms, support functions, limits, the search.

Closed forms used here (frames: {F_c}, z down; forces [N], torques [N m]):

* support of S5: ``h_S5(c) = F_m_h |c_xy| + F_m_z |c_z| - F_z_centre c_z``;
* support of U_T (cone of half-angle alpha = acos L_c around -e3, ball T_m):
  ``T_m |d| cos(max(0, phi - alpha))`` for ``phi < alpha + pi/2``, else 0;
* forces alone: the thrust sets are scaled copies of one convex set, so the reachable forces
  are ``(sum_i T_i) U_T(1)`` and a cylinder (radius h, half-height v, centre z0) is inside iff
  both rims are: ``h <= (z0 - v) tan(alpha)`` and ``h^2 + (z0 + v)^2 <= (sum_i T_i)^2``;
* the *flat triangle* (``prototype_3quad``: three vehicles in the plane z = 0 on a circle of
  radius rho = 0.4 m about the COM, turned here 90 deg about e3 so that the critical torque
  directions, along the edges, are at 0, 60 and 120 deg from e1): holding the vertical force
  ``F = (0, 0, -z)`` with vertical shares ``v_i >= 0`` (sum z), the roll/pitch torque is
  ``e3 x sum_i v_i l_i``, a point of z times the triangle, whose inscribed radius is ``z rho / 2``;
  yaw comes from the horizontal parts and does not bind. With ``z / L_c <= T_m`` the thrust ball
  does not bind either, so the largest torque ball over the segment ``z in [z0 - v, z0 + v]`` has
  radius ``(z0 - v) rho / 2``; with a zero force no thrust at all is possible (every thrust points
  up), so the radius is 0; with one vehicle failed the other two cannot roll about the line
  through them: again 0.

Every test starts from an empty ``_TAU_CACHE``, so a value computed by another test (or by
mutmut's clean run, whose process the mutants' runs are forked from) is never read back. The
searches run at a reduced size (``small_search``, ``tiny_search``): the torque radius then meets
its closed form within ``SEARCH_REL`` and the force margin its boundary within 1e-4, in a
fraction of the full search's second. Where only the arithmetic around the search is under test
(the cache, admissible_wrench_set), the search is replaced by a recorder.
"""
from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
from mavts_controller import wrench_set as W
from mavts_controller.airframe import build_system_model
from mavts_controller.wrench_set import (TAU_SAFETY, WrenchSet, admissible_wrench_set, max_torque_radius,
                                         paper_wrench_set, reachable_support, vehicle_thrust_limits)

SEARCH_REL = 0.05  # the reduced search meets the torque closed forms within this (it never undershoots)
RHO_M = 0.4  # circumradius of prototype_3quad's triangle [m]
TURN_RAD = math.radians(90.0)


@pytest.fixture(autouse=True)
def empty_tau_cache(monkeypatch):
    """Each test sees an empty torque-radius cache (and leaves the shared one untouched)."""
    cache: dict = {}
    monkeypatch.setattr(W, "_TAU_CACHE", cache)
    return cache


@pytest.fixture
def small_search(monkeypatch):
    """The support-function search at a reduced size: 6000 directions, 24 refined starts, 60 rounds.

    Over 50 seeds (DIRECTION_SEED) this meets the flat triangle's torque radius to 1.1 % (the full
    size: to 1e-5), well inside SEARCH_REL."""
    monkeypatch.setattr(W, "N_DIRECTIONS", 6000)
    monkeypatch.setattr(W, "REFINE_ROUNDS", 60)


@pytest.fixture
def tiny_search(monkeypatch):
    """400 directions, 2 refined starts, 20 rounds: enough for the force margin (a search over force
    directions only, which meets its closed-form boundary to 1e-4 over 25 seeds) and for properties
    that need no convergence."""
    monkeypatch.setattr(W, "N_DIRECTIONS", 400)
    monkeypatch.setattr(W, "N_REFINE", 2)
    monkeypatch.setattr(W, "REFINE_ROUNDS", 20)


@pytest.fixture
def flat_triangle(prototype_airframe):
    """prototype_3quad turned 90 deg about e3: (airframe, model, T_m [N], L_c)."""
    c, s = math.cos(TURN_RAD), math.sin(TURN_RAD)
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    a = dataclasses.replace(prototype_airframe, vehicle_positions_m=prototype_airframe.vehicle_positions_m @ turn.T)
    m = build_system_model(a)
    assert np.allclose(np.linalg.norm(m.l_m, axis=1), RHO_M) and np.allclose(m.l_m[:, 2], 0.0)
    return a, m, a.vehicle.max_thrust_N, a.joint_cos_min


@pytest.fixture
def prototype_model(prototype_airframe):
    """The system model of prototype_3quad."""
    return build_system_model(prototype_airframe)


# ----------------------------------------------------------------------------- WrenchSet


def test_contains_is_a_closed_set_on_each_face():
    """A wrench on the rim, a face or the torque sphere is inside with tol = 0 (<=, not <)."""
    ws = WrenchSet(F_m_h_N=5.0, F_m_z_N=2.0, tau_m_Nm=3.0, F_z_centre_N=10.0)
    assert ws.contains([3.0, 4.0, -10.0], [0.0, 0.0, 0.0], tol=0.0)  # |F_xy| = 5 = F_m_h
    assert ws.contains([0.0, 0.0, -12.0], [0.0, 0.0, 0.0], tol=0.0)  # |F_z + 10| = 2 = F_m_z
    assert ws.contains([0.0, 0.0, -8.0], [0.0, 0.0, 0.0], tol=0.0)
    assert ws.contains([0.0, 0.0, -10.0], [0.0, 0.0, 3.0], tol=0.0)  # |tau| = 3 = tau_m
    assert ws.contains([3.0, 4.0, -12.0], [0.0, 3.0, 0.0], tol=0.0)  # a corner of all three
    assert not ws.contains([3.0, 4.0, -12.0], [0.0, 3.0, 1e-6], tol=0.0)


def test_contains_judges_float32_input_in_double_precision():
    """float32 wrenches are compared exactly: 0 + 0.7 N is outside a 0.69999999 N half-height,
    and |(1, 1, 0)| = sqrt(2) N m outside a 1.41421355 N m ball (float32 arithmetic rounds both in)."""
    ws = WrenchSet(F_m_h_N=1.0, F_m_z_N=0.69999999, tau_m_Nm=1.41421355, F_z_centre_N=0.7)
    zero32 = np.zeros(3, dtype=np.float32)
    assert not ws.contains(zero32, np.zeros(3))
    assert not ws.contains(np.array([0.0, 0.0, -0.7]), np.array([1.0, 1.0, 0.0], dtype=np.float32))
    assert ws.contains(np.array([0.0, 0.0, -0.7]), np.array([1.0, 1.0, 0.0], dtype=np.float32) * 0.999)


def test_constraint_values_of_a_torque_with_three_distinct_components():
    """tau = (1, 2, 3) N m, tau_m = 3 N m: 1 + 4 + 9 - 9 = 5 N^2 m^2."""
    ws = WrenchSet(F_m_h_N=1.0, F_m_z_N=1.0, tau_m_Nm=3.0, F_z_centre_N=0.0)
    g = ws.constraint_values(np.zeros(3), np.array([1.0, 2.0, 3.0]))
    assert g[2] == pytest.approx(5.0, abs=1e-12)


def test_shrinking_past_zero_leaves_empty_radii():
    """(44) with balls larger than the set: every radius is 0, not negative, and the centre stays."""
    s = WrenchSet(F_m_h_N=10.0, F_m_z_N=5.0, tau_m_Nm=2.0, F_z_centre_N=100.0).shrunk(20.0, 5.0)
    assert (s.F_m_h_N, s.F_m_z_N, s.tau_m_Nm, s.F_z_centre_N) == (0.0, 0.0, 0.0, 100.0)


@pytest.mark.parametrize("centre", [math.nan, math.inf])
def test_a_non_finite_centre_is_refused_by_name(centre):
    with pytest.raises(ValueError, match=r"WrenchSet\.F_z_centre_N must be finite, got"):
        WrenchSet(F_m_h_N=1.0, F_m_z_N=1.0, tau_m_Nm=1.0, F_z_centre_N=centre)


def test_the_paper_set_is_the_one_of_section_5_1_1(paper_model):
    """35 N, 42 N, 15.2 N m, centred on m_t g."""
    assert paper_wrench_set(paper_model) == WrenchSet(35.0, 42.0, 15.2, paper_model.weight_N)


# ----------------------------------------------------------------------------- support functions


def test_force_support_is_the_cylinder_support_in_given_directions():
    """h_S5(c) by hand for axis and oblique directions; the torque part of c is ignored."""
    h, v, z0 = 3.0, 2.0, 10.0
    C = np.array([
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, -1.0, 0.0, 0.0, 0.0],
        [0.36, 0.48, 0.0, 0.8, 0.0, 0.0],   # |c_xy| = 0.6
        [0.0, 0.6, -0.3, 0.5, 0.2, -0.5],   # c_z = -0.3
        [0.48, 0.0, 0.6, -0.64, 0.0, 0.0],  # c_z = 0.6
    ])
    expected = [h, h, v - z0, v + z0, 0.6 * h, 0.6 * h + 0.3 * v + 0.3 * z0, 0.48 * h + 0.6 * v - 0.6 * z0]
    np.testing.assert_allclose(W._force_support(C, h, v, z0), expected, rtol=0, atol=1e-12)


def test_force_support_is_the_maximum_over_the_rims():
    """Sampled check: the support equals max c . p over points p of the two rim circles."""
    rng = np.random.default_rng(3)
    h, v, z0 = 2.5, 1.5, 7.0
    ang = np.linspace(0.0, 2.0 * math.pi, 3601)
    rims = np.concatenate([np.stack([h * np.cos(ang), h * np.sin(ang), np.full_like(ang, -z0 + s * v)], axis=1)
                           for s in (-1.0, 1.0)])
    C = rng.normal(size=(50, 6))
    C /= np.linalg.norm(C, axis=1, keepdims=True)
    sampled = (C[:, :3] @ rims.T).max(axis=1)
    np.testing.assert_allclose(W._force_support(C, h, v, z0), sampled, rtol=0, atol=1e-5 * h)


def test_thrust_set_support_in_given_directions():
    """h_UT by hand (T_m = 10 N, L_c = 0.6): along -e3 T_m, along +e3 0, sideways T_m sin(alpha),
    on the cone's edge T_m, 60 deg past it T_m / 2, and 0 for the zero vector (without a warning)."""
    T, L = 10.0, 0.6
    alpha = math.acos(L)

    def at(phi, r=1.0):  # direction at angle phi from -e3, in the x-z plane
        return [r * math.sin(phi), 0.0, -r * math.cos(phi)]

    D = np.array([at(0.0), at(0.0, 2.0), at(math.pi), [0.0, 1.0, 0.0], at(alpha), at(0.5 * alpha),
                  at(alpha + math.pi / 3.0), [0.0, 0.0, 0.0], at(alpha + 0.6 * math.pi)])
    expected = [T, 2.0 * T, 0.0, T * math.sqrt(1.0 - L * L), T, T, T / 2.0, 0.0, 0.0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = W._thrust_set_support(D, T, L)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)


def test_reachable_support_uses_each_vehicles_limit(flat_triangle):
    """Straight up (c = -e3 force): h_W = sum_i T_i; with limits (T, T/2, 0): 1.5 T; straight down: 0;
    pure torque about the line to vehicle 1 gets nothing from vehicle 1 (no warning)."""
    a, m, T, _ = flat_triangle
    c_up = np.array([[0.0, 0.0, -1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]])
    np.testing.assert_allclose(reachable_support(c_up, m, a), [3.0 * T, 0.0], atol=1e-9)
    np.testing.assert_allclose(reachable_support(c_up, m, a, np.array([T, 0.5 * T, 0.0])), [1.5 * T, 0.0],
                               atol=1e-9)
    u = m.l_m[0] / np.linalg.norm(m.l_m[0])
    c_roll = np.concatenate([np.zeros(3), u])[None, :]
    d = np.cross(u, m.l_m)  # B_i^T c = c_tau x l_i
    phi = np.arccos(np.clip(-d[:, 2] / np.maximum(np.linalg.norm(d, axis=1), 1e-300), -1.0, 1.0))
    gap = np.maximum(phi - math.acos(a.joint_cos_min), 0.0)
    by_hand = sum(T * float(np.linalg.norm(d[i])) * (math.cos(gap[i]) if gap[i] < 0.5 * math.pi else 0.0)
                  for i in (1, 2))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert reachable_support(c_roll, m, a)[0] == pytest.approx(by_hand, rel=1e-12)


# ----------------------------------------------------------------------------- thrust limits


def test_valid_thrust_limits_are_returned_as_a_read_only_float_vector(prototype_airframe):
    """Limits at both ends of [0, T_m] are valid; a (1, n) array or integers give the same (n,) floats."""
    a = prototype_airframe
    T = a.vehicle.max_thrust_N
    assert vehicle_thrust_limits(a, None) is None
    got = vehicle_thrust_limits(a, [T, 0.5 * T, 0.0])
    np.testing.assert_array_equal(got, [T, 0.5 * T, 0.0])
    assert got.shape == (3,) and got.dtype == np.float64 and not got.flags.writeable
    row = vehicle_thrust_limits(a, np.array([[T, 1.0, 0.0]]))
    assert row.shape == (3,) and row.tolist() == [T, 1.0, 0.0]
    ints = vehicle_thrust_limits(a, [0, 1, 2])
    assert ints.dtype == np.float64 and ints.tolist() == [0.0, 1.0, 2.0]


@pytest.mark.parametrize("limits", [[1.0, 1.0], [1.0, 1.0, 1.0, 1.0], [math.nan, 1.0, 1.0], [1.0, math.inf, 1.0],
                                    [1.0, -1e-9, 1.0], [1.0, 1.0, "T+"]])
def test_invalid_thrust_limits_are_refused_naming_the_bound(prototype_airframe, limits):
    a = prototype_airframe
    T = a.vehicle.max_thrust_N
    limits = [T * (1.0 + 1e-9) if x == "T+" else x for x in limits]
    with pytest.raises(ValueError, match=rf"thrust_limits_N must be 3 values in \[0, T_m = {T:.4g}\] N, got \["):
        vehicle_thrust_limits(a, limits)


# ----------------------------------------------------------------------------- torque radius: closed forms


def test_torque_radius_of_a_vertical_force_is_the_inscribed_radius(flat_triangle, small_search):
    """Point S5 at F = (0, 0, -10 N): tau_sup = 10 N * rho / 2 = 2 N m (the search only overestimates)."""
    a, m, T, L = flat_triangle
    assert 10.0 / L <= T
    got = W._max_torque_radius(m, a, 0.0, 0.0, 10.0)
    assert 10.0 * RHO_M / 2.0 * (1.0 - 1e-9) <= got <= 10.0 * RHO_M / 2.0 * (1.0 + SEARCH_REL)


def test_torque_radius_of_a_vertical_segment_is_set_by_its_upper_end(flat_triangle, small_search):
    """S5 = {F_z in [-20, -12] N}: the weakest member is z = 12 N, tau_sup = 12 N * rho / 2 = 2.4 N m."""
    a, m, T, L = flat_triangle
    assert 20.0 / L <= T
    got = W._max_torque_radius(m, a, 0.0, 4.0, 16.0)
    assert 12.0 * RHO_M / 2.0 * (1.0 - 1e-9) <= got <= 12.0 * RHO_M / 2.0 * (1.0 + SEARCH_REL)


def test_the_search_is_deterministic(flat_triangle, tiny_search):
    """Seeded directions and refinement: the same inputs give the same radius, bit for bit."""
    a, m, _, _ = flat_triangle
    assert W._max_torque_radius(m, a, 0.0, 4.0, 16.0) == W._max_torque_radius(m, a, 0.0, 4.0, 16.0)


def test_a_zero_force_allows_no_torque(flat_triangle, tiny_search):
    """S5 = {0}: reachable (all thrusts 0, support margin exactly 0), and tau_sup = 0."""
    a, m, _, _ = flat_triangle
    assert W._max_torque_radius(m, a, 0.0, 0.0, 0.0) == 0.0


def test_a_failed_vehicle_leaves_no_torque_ball(flat_triangle, small_search):
    """Vehicle 3 failed: (0, 0, -10 N) is still held by the other two, but no roll about their line."""
    a, m, T, _ = flat_triangle
    assert W._max_torque_radius(m, a, 0.0, 0.0, 10.0, np.array([T, T, 0.0])) <= 0.05


def test_the_cache_keys_on_every_input_and_on_the_limits_values(flat_triangle, monkeypatch, empty_tau_cache):
    """max_torque_radius computes once per distinct input: limits None, (T, T, 0), (T, T, T) and the
    cylinder are each a key; equal limits as floats or ints share one; the limits reach the computation."""
    a, m, T, _ = flat_triangle
    calls = []

    def computed(model, airframe, F_m_h, F_m_z, centre, limits=None):
        calls.append(None if limits is None else np.asarray(limits, float).tolist())
        return float(len(calls))

    monkeypatch.setattr(W, "_max_torque_radius", computed)
    assert max_torque_radius(m, a, 0.0, 0.0, 10.0) == 1.0
    assert max_torque_radius(m, a, 0.0, 0.0, 10.0, np.array([30.0, 30.0, 0.0])) == 2.0
    assert max_torque_radius(m, a, 0.0, 0.0, 10.0, np.array([T, T, T])) == 3.0
    assert max_torque_radius(m, a, 0.0, 1.0, 10.0, np.array([T, T, T])) == 4.0
    assert calls == [None, [30.0, 30.0, 0.0], [T, T, T], [T, T, T]]
    assert max_torque_radius(m, a, 0.0, 0.0, 10.0, [30, 30, 0]) == 2.0
    assert max_torque_radius(m, a, 0.0, 0.0, 10.0) == 1.0
    assert max_torque_radius(m, a, 0.0, 1.0, 10.0, [T, T, T]) == 4.0
    assert len(calls) == 4 and len(empty_tau_cache) == 4


# ----------------------------------------------------------------------------- force cylinder reachability


def _largest_radius_N(z0: float, v: float, total_thrust_N: float, cos_alpha: float) -> float:
    """Largest h with the cylinder (h, v, z0) inside total_thrust_N * U_T(1): both rims inside."""
    tan_a = math.sqrt(1.0 - cos_alpha**2) / cos_alpha
    return min((z0 - v) * tan_a, math.sqrt(total_thrust_N**2 - (z0 + v) ** 2))


@pytest.mark.parametrize("z0, v, limits", [(40.0, 10.0, None),       # the cone binds (lower rim)
                                           (80.0, 10.0, None),       # the ball binds (upper rim)
                                           (50.0, 5.0, "one failed")])  # the ball of 2 T_m binds
def test_the_force_cylinder_is_reachable_up_to_its_closed_form_radius(flat_triangle, tiny_search, z0, v, limits):
    a, m, T, L = flat_triangle
    lim = None if limits is None else np.array([T, T, 0.0])
    total = 3.0 * T if lim is None else 2.0 * T
    h_max = _largest_radius_N(z0, v, total, L)
    assert W._max_torque_radius(m, a, (1.0 - 1e-4) * h_max, v, z0, lim) >= 0.0
    with pytest.raises(ValueError, match="not reachable inside U_T"):
        W._max_torque_radius(m, a, (1.0 + 1e-4) * h_max, v, z0, lim)


def test_an_unreachable_force_names_its_support_margin(flat_triangle, tiny_search):
    """F = (0, 0, -105 N) beyond 3 T_m: the margin min_c h_W(c) - h_S5(c) is 3 T_m - 105 N, at c = -e3."""
    a, m, T, _ = flat_triangle
    margin = 3.0 * T - 105.0
    with pytest.raises(ValueError, match=(rf"force cylinder F_m_h=0\.000 N, F_m_z=0\.000 N, centre=105\.000 N is not "
                                          rf"reachable inside U_T \(support margin {margin:.3g} N, bound >= 0\)")):
        W._max_torque_radius(m, a, 0.0, 0.0, 105.0)


# ----------------------------------------------------------------------------- admissible_wrench_set


@pytest.fixture
def torque_radius_calls(monkeypatch):
    """Replace the search by a recorder returning 2 N m: admissible_wrench_set's own arithmetic, in ms."""
    calls = []

    def computed(model, airframe, F_m_h, F_m_z, centre, limits=None):
        calls.append(((F_m_h, F_m_z, centre), None if limits is None else np.asarray(limits).tolist()))
        return 2.0

    monkeypatch.setattr(W, "_max_torque_radius", computed)
    return calls


def test_hover_band_member_follows_its_formulas(prototype_airframe, prototype_model, torque_radius_calls):
    """F_m_h = m_t g sqrt(1 - c_lo^2) + m_F, centre m_t g (c_lo + c_hi)/2, F_m_z = m_t g (c_hi - c_lo)/2 + m_F,
    tau_m = TAU_SAFETY * the supremum for that cylinder with every vehicle at T_m."""
    a, m = prototype_airframe, prototype_model
    d, mg = a.wrench_set, prototype_model.weight_N
    assert d.centre == "hover_band"
    ws = admissible_wrench_set(m, a)
    F_m_h = mg * math.sqrt(1.0 - d.hover_tilt_cos_min**2) + d.force_margin_N
    centre = mg * (d.hover_tilt_cos_min + d.hover_tilt_cos_max) / 2.0
    F_m_z = mg * (d.hover_tilt_cos_max - d.hover_tilt_cos_min) / 2.0 + d.force_margin_N
    assert (ws.F_m_h_N, ws.F_m_z_N, ws.F_z_centre_N) == pytest.approx((F_m_h, F_m_z, centre), rel=1e-12)
    assert ws.tau_m_Nm == pytest.approx(TAU_SAFETY * 2.0, rel=1e-12)
    [(cylinder, limits)] = torque_radius_calls
    assert cylinder == pytest.approx((F_m_h, F_m_z, centre), rel=1e-12) and limits is None


def test_gravity_member_follows_the_papers_centre(prototype_airframe, prototype_model, torque_radius_calls):
    """centre 'gravity': F_z_centre = m_t g, F_m_z = m_t g (1 - c_lo) + m_F (F_m_h as for the band)."""
    a = dataclasses.replace(prototype_airframe, wrench_set=dataclasses.replace(prototype_airframe.wrench_set,
                                                                               centre="gravity"))
    m, d, mg = prototype_model, a.wrench_set, prototype_model.weight_N
    ws = admissible_wrench_set(m, a)
    F_m_h = mg * math.sqrt(1.0 - d.hover_tilt_cos_min**2) + d.force_margin_N
    F_m_z = mg * (1.0 - d.hover_tilt_cos_min) + d.force_margin_N
    assert (ws.F_m_h_N, ws.F_m_z_N, ws.F_z_centre_N) == pytest.approx((F_m_h, F_m_z, mg), rel=1e-12)
    [(cylinder, limits)] = torque_radius_calls
    assert cylinder == pytest.approx((F_m_h, F_m_z, mg), rel=1e-12) and limits is None


def test_thrust_limits_reach_the_torque_radius_and_keep_the_cylinder(prototype_airframe, prototype_model,
                                                                      torque_radius_calls):
    """Vehicle 3 at half of T_m: the same S5, and the supremum is asked for with the checked limits."""
    a, m = prototype_airframe, prototype_model
    T = a.vehicle.max_thrust_N
    full = admissible_wrench_set(m, a)
    reduced = admissible_wrench_set(m, a, [T, T, 0.5 * T])
    assert (reduced.F_m_h_N, reduced.F_m_z_N, reduced.F_z_centre_N) == (full.F_m_h_N, full.F_m_z_N,
                                                                         full.F_z_centre_N)
    assert [limits for _, limits in torque_radius_calls] == [None, [T, T, 0.5 * T]]
    with pytest.raises(ValueError, match="thrust_limits_N must be 3 values"):
        admissible_wrench_set(m, a, [T, T])


# ----------------------------------------------------------------------------- the local search


def test_refinement_finds_the_smallest_eigenvalue_and_stays_on_the_sphere():
    """min of x^T A x over the unit sphere in R^6 is A's smallest eigenvalue (1, at +-e3), found from
    non-unit starts; every point handed to fn is a unit vector."""
    A = np.diag([3.0, 2.0, 1.0, 5.0, 4.0, 6.0])
    norms = []

    def fn(X):
        norms.append(np.linalg.norm(X, axis=1))
        return np.einsum("ij,jk,ik->i", X, A, X)

    starts = 2.5 * np.array([[1.0, 1.0, 0.2, 0.0, 0.0, 0.0], [0.0, 0.3, 0.1, 1.0, 0.0, 0.5]])
    best = W._refine_minimum(fn, starts, np.random.default_rng(11))
    assert 1.0 - 1e-12 <= best <= 1.0 + 1e-9
    assert np.allclose(np.concatenate(norms), 1.0, rtol=0, atol=1e-12)


def test_refinement_stops_when_no_round_improves():
    """On a flat function no round improves, so the step halves every round and the search stops after
    ceil(log2(REFINE_STEP0 / REFINE_STEP_MIN)) rounds: that many calls plus the first."""
    calls = []

    def flat(X):
        calls.append(X.shape[0])
        return np.zeros(X.shape[0])

    starts = np.eye(6)[:3]
    assert W._refine_minimum(flat, starts, np.random.default_rng(1)) == 0.0
    rounds = math.ceil(math.log2(W.REFINE_STEP0 / W.REFINE_STEP_MIN))
    assert rounds < W.REFINE_ROUNDS
    assert calls == [3] + [3 * W.REFINE_CANDIDATES] * rounds

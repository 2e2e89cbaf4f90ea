"""The allocation solver where the main tests do not look: the module function's cache, input checks, the
projection onto U_T, the warm start and iteration counts, the bounded "closest" fallback and the line search.

Each expectation is derived here from the definitions (the cone and ball of U_T, U_w, the KKT conditions of
the minimum-norm problem), not from the allocator's own intermediate results.
"""
import math

import numpy as np
import pytest
from mavts_controller.airframe import build_system_model
from mavts_controller.allocation import Allocator, allocate
from support.scopes import shared_scope
from test_blind_spots_allocation import in_U_T


# ----------------------------------------------------------------------------- helpers of the solver tests

@pytest.fixture(scope=shared_scope)
def paper_ws(paper_model, paper_airframe):
    """U_w of ``paper_6quad`` (computed once; passed to the allocators so none computes its own)."""
    from mavts_controller.wrench_set import admissible_wrench_set

    return admissible_wrench_set(paper_model, paper_airframe)


def project_U_T(D: np.ndarray, limits_N: np.ndarray, cos_min: float) -> np.ndarray:
    """Row-wise Euclidean projection onto {|Y| <= T_m, angle(Y, -e3) <= acos L_c}, written from the second-order
    cone formula: inside -> D; in the polar cone -> 0; else onto the nearest generator; then into the ball
    (for a cone and a ball centred at its apex, P_ball(P_cone(D)) is the projection onto the intersection)."""
    t = math.sqrt(1.0 - cos_min**2) / cos_min
    out = np.zeros_like(D)
    for i, d in enumerate(D):
        s, r = -d[2], math.hypot(d[0], d[1])
        if r <= t * s:
            p = d.copy()
        elif t * r <= -s:
            p = np.zeros(3)
        else:
            g = np.array([t * d[0] / r, t * d[1] / r, -1.0])  # generator through d's azimuth
            p = (d @ g) / (g @ g) * g
        n = np.linalg.norm(p)
        out[i] = p if n <= limits_N[i] else p * (limits_N[i] / n) if n > 0.0 else p
    return out


def uw_projection(u: np.ndarray, ws) -> np.ndarray:
    """Closed-form projection onto S5 x S7: horizontal force onto its disc, vertical onto its interval, torque
    onto its ball."""
    out = u.copy()
    rh, rt = math.hypot(u[0], u[1]), np.linalg.norm(u[3:])
    if rh > ws.F_m_h_N:
        out[:2] *= ws.F_m_h_N / rh
    out[2] = min(max(u[2], -ws.F_z_centre_N - ws.F_m_z_N), -ws.F_z_centre_N + ws.F_m_z_N)
    if rt > ws.tau_m_Nm:
        out[3:] *= ws.tau_m_Nm / rt
    return out


# ----------------------------------------------------------------------------- the module function's cache

def test_the_module_function_keys_its_allocators_by_model_and_airframe(paper_airframe, paper_model, paper_ws):
    """Same model with two airframes (T_m 32.99 N and 60 N), and two models (two geometries) with one airframe:
    each call is allocated with its own pair. 220 N straight up is 36.7 N a vehicle: beyond 32.99 N, within 60 N."""
    import dataclasses

    strong = dataclasses.replace(paper_airframe, vehicle=dataclasses.replace(paper_airframe.vehicle, max_thrust_N=60.0))
    u = np.array([0.0, 0.0, -220.0, 0.0, 0.0, 0.0])
    weak_result = allocate(u[:3], u[3:], paper_model, paper_airframe)
    strong_result = allocate(u[:3], u[3:], paper_model, strong)
    assert not weak_result.feasible and weak_result.method == "projected_Uw"
    assert strong_result.feasible and strong_result.method == "min_norm"
    np.testing.assert_allclose(strong_result.thrust_vectors_N, np.tile([0.0, 0.0, -220.0 / 6.0], (6, 1)), atol=1e-9)
    # a second geometry (positions 1.5x) used with the same airframe object
    wide = build_system_model(dataclasses.replace(paper_airframe,
                                                  vehicle_positions_m=1.5 * paper_airframe.vehicle_positions_m))
    v = np.array([3.0, -2.0, -100.0, 2.0, -1.5, 0.8])
    for model in (paper_model, wide, paper_model):
        result = allocate(v[:3], v[3:], model, paper_airframe)
        np.testing.assert_allclose(np.asarray(model.B) @ result.thrust_vectors_N.ravel(), v, atol=1e-9)


def test_the_module_function_keeps_its_warm_start(paper_airframe, paper_model, paper_ws):
    """Its allocator persists between calls: the same Newton-path wrench again starts from the multiplier that
    solved it, so it is solved in 0 iterations with the same thrust vectors."""
    import dataclasses

    airframe = dataclasses.replace(paper_airframe)  # an airframe no other test's cache entry holds
    F, tau = np.array([70.0, 0.0, -88.0]), np.array([5.0, 5.0, 5.0])
    first = allocate(F, tau, paper_model, airframe)
    again = allocate(F, tau, paper_model, airframe)
    assert first.method == "newton" and first.iterations >= 1
    assert again.method == "newton" and again.iterations == 0 and again.feasible
    np.testing.assert_array_equal(again.thrust_vectors_N, first.thrust_vectors_N)


# ----------------------------------------------------------------------------- input checks

def test_a_wrench_not_made_of_two_finite_3_vectors_is_refused_by_name(paper_airframe, paper_model):
    """One part of the wrong shape (a (3, 1) column, a 2-vector) or a missing component (None) raises the
    ValueError that names the wrench, not a numpy error."""
    allocator = Allocator(paper_model, paper_airframe)
    for F, tau in (([[0.0], [0.0], [-100.0]], [0.0, 0.0, 0.0]), ([0.0, -100.0], [0.0, 0.0, 0.0]),
                   ([0.0, 0.0, -100.0], [[0.0], [0.0], [0.0]])):
        with pytest.raises(ValueError, match=r"\(F_0d_N, tau_0d_Nm\) must be two finite 3-vectors"):
            allocator.allocate(F, tau)
    for F, tau in (([None, 0.0, -100.0], [0.0, 0.0, 0.0]), ([0.0, 0.0, -100.0], [0.0, None, 0.0])):
        with pytest.raises(ValueError, match="finite 3-vectors"):
            allocator.allocate(F, tau)


def test_a_vehicle_limited_below_1_N_still_takes_its_share(paper_airframe, paper_model):
    """A 0.5 N limit is a weak vehicle, not a failed one: 1.2 N straight up is 0.2 N each, its share included."""
    limits = np.array([paper_airframe.vehicle.max_thrust_N] * 5 + [0.5])
    allocator = Allocator(paper_model, paper_airframe, thrust_limits_N=limits)
    result = allocator.allocate([0.0, 0.0, -1.2], [0.0, 0.0, 0.0])
    assert result.method == "min_norm"
    np.testing.assert_allclose(result.thrust_vectors_N, np.tile([0.0, 0.0, -0.2], (6, 1)), atol=1e-12)


# ----------------------------------------------------------------------------- the projection onto U_T

def test_the_projection_onto_U_T_matches_the_cone_and_ball_formula(paper_airframe, paper_model):
    """Inside -> D (J = I), polar cone -> 0 (J = 0), side -> nearest generator, beyond T_m -> scaled onto the
    sphere; a failed vehicle (T_m = 0) -> 0 for every D, finite (also for D = 0 and D in the polar cone)."""
    T_m = paper_airframe.vehicle.max_thrust_N
    limits = np.array([T_m] * 5 + [0.0])
    allocator = Allocator(paper_model, paper_airframe, thrust_limits_N=limits)
    cases = (
        np.array([[1.0, 0.0, -5.0], [0.5, 0.0, 3.0], [4.0, 3.0, -1.0], [0.0, 0.0, -50.0], [0.0, 0.0, 0.0],
                  [0.0, 0.0, 2.0]]),
        np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 4.0], [-3.0, 1.0, 0.5], [30.0, 0.0, -2.0], [0.0, 0.0, -10.0],
                  [0.0, 0.0, 0.0]]),
        np.array([[0.2, -0.1, -1.0]] * 5 + [[1.0, 0.0, -5.0]]),
    )
    for D in cases:
        P, J = allocator._project(D, True)
        P_only, none = allocator._project(D, False)
        expected = project_U_T(D, limits, paper_airframe.joint_cos_min)
        np.testing.assert_allclose(P, expected, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(P_only, P)
        assert none is None and np.all(np.isfinite(J))
        np.testing.assert_array_equal(P[5], np.zeros(3))
        np.testing.assert_array_equal(J[5], np.zeros((3, 3)))
    P, J = allocator._project(cases[0], True)
    np.testing.assert_array_equal(J[0], np.eye(3))  # inside
    np.testing.assert_array_equal(J[1], np.zeros((3, 3)))  # polar


def test_the_fast_path_membership_slack_is_inclusive(paper_airframe, paper_model):
    """``within MEMBERSHIP_TOL``: r = tan(a) s + MEMBERSHIP_TOL exactly is inside, anything further is not."""
    from mavts_controller.allocation import MEMBERSHIP_TOL

    allocator = Allocator(paper_model, paper_airframe)
    s = 10.0
    edge = allocator.tan_a * s + MEMBERSHIP_TOL
    Y = np.tile([0.0, 0.0, -s], (6, 1))
    Y[2] = [edge, 0.0, -s]
    assert allocator._in_U_T(Y)
    Y[2, 0] = np.nextafter(edge, np.inf)
    assert not allocator._in_U_T(Y)


def test_newton_accepts_a_residual_of_exactly_RESIDUAL_TOL(paper_airframe, paper_model):
    """``converged means |B Y - u| <= RESIDUAL_TOL``: with lam = (0, 0, -10, 0, 0, 0) every vehicle gives
    (0, 0, -10) N (inside U_T; the symmetric layout makes B Y = (0, 0, -60, 0, 0, 0) exact), and u off it by
    1e-7 N in x is accepted at once."""
    from mavts_controller.allocation import RESIDUAL_TOL

    allocator = Allocator(paper_model, paper_airframe)
    lam = np.array([0.0, 0.0, -10.0, 0.0, 0.0, 0.0])
    u = np.array([-RESIDUAL_TOL, 0.0, -60.0, 0.0, 0.0, 0.0])
    _, P, iterations, converged = allocator._newton(u, lam, 0.0, 0)
    assert converged and iterations == 0
    np.testing.assert_array_equal(P, np.tile([0.0, 0.0, -10.0], (6, 1)))


def test_a_wrench_set_without_horizontal_force_or_torque_projects_onto_its_vertical_interval(
        paper_airframe, paper_model):
    """F_m_h = tau_m = 0 (a valid WrenchSet): 7 T_m straight up is unreachable and is projected onto the
    interval [-(3 + 2) T_m, -(3 - 2) T_m], i.e. 5 T_m, shared equally."""
    from mavts_controller.wrench_set import WrenchSet

    T_m = paper_airframe.vehicle.max_thrust_N
    allocator = Allocator(paper_model, paper_airframe, wrench_set=WrenchSet(0.0, 2.0 * T_m, 0.0, 3.0 * T_m))
    result = allocator.allocate([0.0, 0.0, -7.0 * T_m], [0.0, 0.0, 0.0])
    assert result.method == "projected_Uw" and not result.feasible
    np.testing.assert_allclose(result.achieved_wrench, [0.0, 0.0, -5.0 * T_m, 0.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(result.thrust_vectors_N, np.tile([0.0, 0.0, -5.0 * T_m / 6.0], (6, 1)), atol=1e-9)


# ----------------------------------------------------------------------------- warm start and iteration counts

def test_a_repeated_newton_wrench_is_solved_from_its_own_multiplier(paper_airframe, paper_model, paper_ws):
    """Warm start: the multiplier that solved a wrench has |B Y - u| <= tol for it, so the same wrench next
    tick takes 0 Newton iterations and gives the same thrust vectors."""
    allocator = Allocator(paper_model, paper_airframe, paper_ws)
    F, tau = np.array([70.0, 0.0, -88.0]), np.array([5.0, 5.0, 5.0])
    first = allocator.allocate(F, tau)
    again = allocator.allocate(F, tau)
    assert first.method == "newton" and first.feasible and first.iterations >= 1
    assert again.method == "newton" and again.feasible and again.iterations == 0
    np.testing.assert_array_equal(again.thrust_vectors_N, first.thrust_vectors_N)


def test_after_a_projection_the_achieved_wrench_is_solved_from_the_projected_multiplier(
        paper_airframe, paper_model, paper_ws):
    """The multiplier of a ``projected_Uw`` result is kept: its achieved wrench B Y, asked for next tick, is met
    by the same Y in 0 iterations; a fresh allocator needs Newton steps for it."""
    allocator = Allocator(paper_model, paper_airframe, paper_ws)
    projected = allocator.allocate([120.0, -80.0, -90.0], [8.0, -9.0, 6.0])
    assert projected.method == "projected_Uw"
    w = projected.achieved_wrench
    again = allocator.allocate(w[:3], w[3:])
    assert again.method == "newton" and again.feasible and again.iterations == 0
    np.testing.assert_array_equal(again.thrust_vectors_N, projected.thrust_vectors_N)
    fresh = Allocator(paper_model, paper_airframe, paper_ws).allocate(w[:3], w[3:])
    assert fresh.feasible and fresh.iterations >= 1
    np.testing.assert_allclose(fresh.thrust_vectors_N, projected.thrust_vectors_N, atol=1e-6)


def test_a_roll_torque_that_idles_two_vehicles_takes_one_newton_step(paper_airframe, paper_model, paper_ws):
    """u = (0, 0, -40 N, 15 N m, 0, 0): the minimum-norm point has vehicles 5 and 6 (y = +0.45 m) pushing down.
    KKT by hand: the four others carry u by their own minimum-norm solution, lam = (B_S B_S^T)^-1 u, and
    B_i^T lam of the idle two is in the polar cone. On these linear pieces one Newton step is exact."""
    B = np.asarray(paper_model.B)
    B_S = B[:, :12]
    lam = np.linalg.solve(B_S @ B_S.T, np.array([0.0, 0.0, -40.0, 15.0, 0.0, 0.0]))
    Y_S = (B_S.T @ lam).reshape(4, 3)
    t = math.sqrt(1 - paper_airframe.joint_cos_min**2) / paper_airframe.joint_cos_min
    assert np.all(np.hypot(Y_S[:, 0], Y_S[:, 1]) < t * -Y_S[:, 2])  # inside the cone
    assert np.all(np.linalg.norm(Y_S, axis=1) < paper_airframe.vehicle.max_thrust_N)
    for i in (4, 5):
        D = B[:, 3 * i:3 * i + 3].T @ lam
        assert t * math.hypot(D[0], D[1]) <= D[2]  # polar: the projection is 0
    result = Allocator(paper_model, paper_airframe, paper_ws).allocate([0.0, 0.0, -40.0], [15.0, 0.0, 0.0])
    assert result.method == "newton" and result.feasible and result.iterations == 1
    np.testing.assert_allclose(result.thrust_vectors_N, np.vstack([Y_S, np.zeros((2, 3))]), atol=1e-9)


def corner_wrench(ws, horizontal_fraction: float) -> np.ndarray:
    """A wrench of the U_w corner region: horizontal force at ``horizontal_fraction`` of F_m_h, torque at 0.999
    tau_m (directions fixed); from the pseudo-inverse start it needs 7 Newton iterations."""
    d = np.array([55.660693, -53.233918]) / math.hypot(55.660693, -53.233918)
    tau = np.array([5.94132, -6.6243, -5.350131])
    return np.concatenate([horizontal_fraction * ws.F_m_h_N * d, [-85.720447],
                           0.999 * ws.tau_m_Nm * tau / np.linalg.norm(tau)])


def test_inside_U_w_newton_has_its_full_budget_outside_only_the_brief_try(paper_airframe, paper_model, paper_ws):
    """In U_w (horizontal 0.999 F_m_h) the wrench needs more than OUTSIDE_UW_MAX_ITER iterations and is met
    exactly; 1e-6 outside (1.000001 F_m_h; also 1e-11 outside: reachable but not in U_w) the same work exceeds the brief try, so u
    is projected onto U_w: the try's OUTSIDE_UW_MAX_ITER iterations plus the projected wrench's."""
    from mavts_controller.allocation import NEWTON_MAX_ITER, OUTSIDE_UW_MAX_ITER

    inside = Allocator(paper_model, paper_airframe, paper_ws).allocate(*np.split(corner_wrench(paper_ws, 0.999), 2))
    assert inside.method == "newton" and inside.feasible
    assert OUTSIDE_UW_MAX_ITER < inside.iterations <= NEWTON_MAX_ITER
    for fraction in (1.000001, 1.0 + 1e-11):  # 8e-5 N and 8e-10 N outside
        u = corner_wrench(paper_ws, fraction)
        outside = Allocator(paper_model, paper_airframe, paper_ws).allocate(u[:3], u[3:])
        assert outside.method == "projected_Uw" and not outside.feasible, fraction
        np.testing.assert_allclose(outside.achieved_wrench, uw_projection(u, paper_ws), atol=1e-7)
        assert outside.iterations > OUTSIDE_UW_MAX_ITER


# ----------------------------------------------------------------------------- the bounded "closest" fallback

def test_the_closest_fallback_minimises_the_penalised_thrust_over_U_T(paper_airframe, paper_model):
    """Reached when the projected wrench is not allocatable either: here a stand-in U_w that wrongly contains
    everything (so u itself is "projected"). The fallback minimises theta(lam) + reg/2 lam^T W lam with
    reg = 1/REGULARISED_RHO and W = diag(1, 1, 1, 1/w^2, ...) (w = TORQUE_WEIGHT_M), whose primal is
        min over U_T of 1/2 |Y|^2 + rho/2 (|F err|^2 + w^2 |tau err|^2).
    Checked by the projected-gradient fixed point Y = P_UT(Y - s grad) (own projection); iterations are the
    three runs: NEWTON_MAX_ITER (u "in U_w") + PROJECTED_MAX_ITER + 1..CLOSEST_MAX_ITER."""
    from mavts_controller.allocation import (CLOSEST_MAX_ITER, NEWTON_MAX_ITER, PROJECTED_MAX_ITER, REGULARISED_RHO,
                                             TORQUE_WEIGHT_M)
    from mavts_controller.wrench_set import WrenchSet

    B = np.asarray(paper_model.B)
    limits = np.full(6, paper_airframe.vehicle.max_thrust_N)
    metric = np.array([1.0, 1.0, 1.0] + [TORQUE_WEIGHT_M**2] * 3)
    everything = WrenchSet(1e4, 1e4, 1e4, 0.0)
    for u in (np.array([150.0, 0.0, -100.0, 0.0, 0.0, 0.0]), np.array([0.0, 0.0, -500.0, 0.0, 0.0, 30.0]),
              np.array([0.0, 0.0, -500.0, 20.0, -25.0, 30.0])):
        allocator = Allocator(paper_model, paper_airframe, wrench_set=everything)
        result = allocator.allocate(u[:3], u[3:])
        assert result.method == "closest" and not result.feasible
        assert NEWTON_MAX_ITER + PROJECTED_MAX_ITER < result.iterations <= (
            NEWTON_MAX_ITER + PROJECTED_MAX_ITER + CLOSEST_MAX_ITER)
        Y = result.thrust_vectors_N
        assert in_U_T(Y, limits, paper_airframe.joint_cos_min)
        np.testing.assert_allclose(result.residual, B @ Y.ravel() - u, atol=1e-9)
        grad = Y.ravel() + REGULARISED_RHO * B.T @ (metric * (B @ Y.ravel() - u))
        step = 1e-6
        moved = project_U_T((Y.ravel() - step * grad).reshape(6, 3), limits, paper_airframe.joint_cos_min)
        assert np.max(np.abs(moved - Y)) / step <= 1e-9 * np.max(np.abs(grad)), u
        # the penalised problem's multiplier is no warm start: the next tick runs as on a fresh allocator
        w = result.achieved_wrench
        after = allocator.allocate(w[:3], w[3:])
        fresh = Allocator(paper_model, paper_airframe, wrench_set=everything).allocate(w[:3], w[3:])
        assert (after.method, after.iterations) == (fresh.method, fresh.iterations)
        np.testing.assert_array_equal(after.thrust_vectors_N, fresh.thrust_vectors_N)


# ----------------------------------------------------------------------------- the line search

def u_w_wrenches(ws, rng: np.random.Generator, start: str, n: int):
    """``n`` wrenches of U_w (horizontal force and torque on their radii times f in [0.3, 1]) with a start
    multiplier each: "perturbed" = the pseudo-inverse multiplier lam0 plus noise of lam0's own size, "polar" =
    (0, 0, c, 0, 0, 0), c > 0, where every vehicle is idle (J = 0: only the damping keeps H invertible)."""
    out = []
    for _ in range(n):
        f = rng.uniform(0.3, 1.0)
        d = rng.normal(size=2)
        d /= np.linalg.norm(d)
        F = np.array([*(d * ws.F_m_h_N * f), -ws.F_z_centre_N + ws.F_m_z_N * f * rng.uniform(-1, 1)])
        t = rng.normal(size=3)
        u = np.concatenate([F, t / np.linalg.norm(t) * ws.tau_m_Nm * f])
        out.append((u, rng.normal(size=6) if start == "perturbed" else rng.uniform(0.1, 10.0)))
    return out


def test_newton_with_backtracking_recovers_from_poor_start_multipliers(paper_airframe, paper_model, paper_ws):
    """Semismooth Newton with Armijo backtracking (and the gradient-drop acceptance) from poor starts converges
    to the unique allocation, the one the allocator finds from its own start.

    Perturbed starts: of 25 seeded wrenches, at least 23 within NEWTON_MAX_ITER (the method is not globally
    convergent from every start: two of these take longer). Polar starts: the first Newton step is u/damping,
    which backtracking must cut by 2^-30; three seeded cases (indices 2, 9, 12 of the sample) from which the
    method gets out within 40 iterations."""
    from mavts_controller.allocation import NEWTON_MAX_ITER

    allocator = Allocator(paper_model, paper_airframe, paper_ws)
    converged = 0
    for u, noise in u_w_wrenches(paper_ws, np.random.default_rng(5), "perturbed", 25):
        lam0 = allocator.BBt_inv @ u
        _, Y, _, ok = allocator._newton(u, lam0 + noise * np.linalg.norm(lam0) / math.sqrt(6.0), 0.0, NEWTON_MAX_ITER)
        if ok:
            converged += 1
            reference = Allocator(paper_model, paper_airframe, paper_ws).allocate(u[:3], u[3:])
            np.testing.assert_allclose(Y, reference.thrust_vectors_N, atol=1e-6)
    assert converged >= 23
    sample = u_w_wrenches(paper_ws, np.random.default_rng(5), "polar", 13)
    for k in (2, 9, 12):
        u, c = sample[k]
        _, Y, _, ok = allocator._newton(u, np.array([0.0, 0.0, c, 0.0, 0.0, 0.0]), 0.0, 40)
        assert ok, k
        reference = Allocator(paper_model, paper_airframe, paper_ws).allocate(u[:3], u[3:])
        np.testing.assert_allclose(Y, reference.thrust_vectors_N, atol=1e-6)


def test_wrenches_of_U_w_whose_last_newton_steps_need_the_gradient_drop_are_met_exactly(
        paper_airframe, paper_model, paper_ws):
    """Lemma 1 / U_w: every wrench of U_w is allocatable, so Newton must end feasible. For these three
    (seeded samples of the U_w corner region) theta's rounding hides the decrease of the last steps, which are
    accepted by the drop of |grad| instead."""
    wrenches = (
        [-59.46517704062619, -11.042917064910851, -92.4744115021051, -3.96472866671234, -9.337914705600818,
         -2.211066433834717],
        [11.247451752507368, 48.88843261279929, -85.50164572708174, -4.655411685342323, -7.565176855028843,
         5.375851599204661],
        [76.87623852025408, -4.6911261974814416, -92.42935037931402, 2.848469482182779, -7.650998961406966,
         4.617918259510643],
    )
    for u in map(np.array, wrenches):
        assert paper_ws.contains(u[:3], u[3:])
        result = Allocator(paper_model, paper_airframe, paper_ws).allocate(u[:3], u[3:])
        assert result.method == "newton" and result.feasible, u
        assert np.linalg.norm(result.residual) <= 1e-7


def test_the_closest_fallback_is_bounded_even_when_it_does_not_converge(paper_airframe, paper_model):
    """A wrench (seeded sample) whose penalised problem is not solved within CLOSEST_MAX_ITER: the result is
    still a projection (in U_T), reports its residual, and the tick's work stays within the three budgets."""
    from mavts_controller.allocation import CLOSEST_MAX_ITER, NEWTON_MAX_ITER, PROJECTED_MAX_ITER
    from mavts_controller.wrench_set import WrenchSet

    u = np.array([143.6638054439646, -29.970319359987, -95.14808698466707, 46.37462553638436, 16.35316568062934,
                  -15.15686206842054])
    allocator = Allocator(paper_model, paper_airframe, wrench_set=WrenchSet(1e4, 1e4, 1e4, 0.0))
    result = allocator.allocate(u[:3], u[3:])
    assert result.method == "closest" and not result.feasible
    assert result.iterations == NEWTON_MAX_ITER + PROJECTED_MAX_ITER + CLOSEST_MAX_ITER
    assert in_U_T(result.thrust_vectors_N, np.full(6, paper_airframe.vehicle.max_thrust_N),
                  paper_airframe.joint_cos_min)
    np.testing.assert_allclose(result.residual, np.asarray(paper_model.B) @ result.thrust_vectors_N.ravel() - u,
                               atol=1e-9)

"""Tests of the nominal NMPC (42): model, transcription, solver, fallbacks, cache."""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest
from mavts_bringup.faults.sim_harness import FaultySolver
from mavts_controller.airframe import build_system_model, load_airframe
from mavts_controller.mpc import model as nm
from mavts_controller.mpc import problem as npb
from mavts_controller.mpc.nominal_mpc import NominalMpc
from mavts_controller.mpc.terminal import attitude_error_lee, saturate_wrench, terminal_values, terminal_wrench
from mavts_controller.mpc.types import MpcConfig, MpcConstraints, MpcWeights, NominalModel, Obstacle
from mavts_controller.so3 import exp_so3
from mavts_controller.state import LoadReference
from scipy.spatial import HalfspaceIntersection

from mavts_controller import solver_cache
from support.scopes import shared_scope

SEED = 20261213
# the paper_6quad numbers, so this module and test_algorithm share one compiled solver
_SYSTEM = build_system_model(load_airframe("paper_6quad"))
M_T = _SYSTEM.m_t_kg
M_INERTIA = np.array(_SYSTEM.M_t_kg_m2)
G = _SYSTEM.gravity_m_s2
P0 = np.array([2.3, 0.4, 10.5])
GOAL_R = exp_so3(-0.6 * np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0))
GOAL = LoadReference(np.zeros(3), GOAL_R)
R_START = exp_so3([0.0, 0.0, 0.3]) @ exp_so3(0.4 * np.array([1.0, 1.0, 0.0]))


def weights() -> MpcWeights:
    return MpcWeights(q11=0.5, q12=0.5, r1=1e-3, q21=0.1, q22=0.1, r2=1e-4, h11=1.0, h21=1.0,
                      h22=1.0, k6=1.0, k7=2.0, k8=0.8, k9=1.6)


def constraints(obstacles: tuple[Obstacle, ...] = (Obstacle(P0 / 2, 1.5),)) -> MpcConstraints:
    return MpcConstraints(tilt_cos_min=0.81, tilt_cos_max=0.84, omega_max_rad_s=0.9,
                          force_h_centre_N=np.zeros(2), force_h_radius_N=72.0,
                          force_z_min_N=-103.0, force_z_max_N=-87.0, torque_max_Nm=8.0,
                          eps_r=0.05, eps_t=0.3, obstacles=obstacles, obstacle_inflation_m=0.3)


MODEL = NominalModel(M_T, M_INERTIA, G)
# no time budget unless a test is about it: a loaded CI machine must not make
# the results depend on wall-clock time
NO_BUDGET = MpcConfig(time_budget_s=math.inf)


@pytest.fixture(scope=shared_scope)  # built per test in mutmut's coverage pass (docs/mutation.md)
def mpc() -> NominalMpc:
    return NominalMpc(MODEL, constraints(), weights(), NO_BUDGET)


def start_state() -> np.ndarray:
    return nm.pack_state(P0, R_START, np.zeros(3), np.zeros(3))


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    return exp_so3(rng.uniform(-math.pi, math.pi, 3) / math.sqrt(3.0))


# ------------------------------------------------------------------ model
def test_casadi_and_numpy_dynamics_agree() -> None:
    rng = np.random.default_rng(SEED)
    f = nm.dynamics_function(M_T, M_INERTIA, G)
    for _ in range(20):
        x = nm.pack_state(rng.normal(size=3), random_rotation(rng), rng.normal(size=3),
                          rng.normal(size=3))
        u = rng.normal(size=6) * 20.0
        np.testing.assert_allclose(np.ravel(f(x, u).full()),
                                   nm.dynamics_numpy(x, u, M_T, M_INERTIA, G), atol=1e-12)


def test_rk4_keeps_rotation_and_matches_free_rotation() -> None:
    # Torque-free spin about a principal axis: R(t) = R0 exp(t ω̂), exactly.
    w = np.array([0.0, 0.0, 0.8])
    x = nm.pack_state(np.zeros(3), np.eye(3), np.zeros(3), w)
    u = np.concatenate([[0.0, 0.0, -M_T * G], np.zeros(3)])  # hover
    F = nm.discrete_function(M_T, M_INERTIA, G, 0.1)
    for _ in range(10):
        x = np.ravel(F(x, u).full())
    R = x[nm.ROT].reshape(3, 3)
    np.testing.assert_allclose(R, exp_so3(w * 1.0), atol=1e-6)
    np.testing.assert_allclose(x[nm.POS], 0.0, atol=1e-9)


def test_trace_cost_is_a_sum_of_squares() -> None:
    # ½ tr(I − R_dᵀR) = ¼‖R − R_d‖_F², used for the Gauss-Newton terminal residual.
    rng = np.random.default_rng(SEED)
    for _ in range(50):
        R, Rd = random_rotation(rng), random_rotation(rng)
        assert 0.5 * np.trace(np.eye(3) - Rd.T @ R) == pytest.approx(
            0.25 * np.sum((R - Rd) ** 2), abs=1e-12)


def test_input_polytopes_lie_inside_the_sets() -> None:
    normals = np.array([d for d in itertools.product((-1.0, 0.0, 1.0), repeat=3) if any(d)])
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    np.testing.assert_allclose(normals, npb.BALL_NORMALS)
    hs = HalfspaceIntersection(np.hstack([normals, -np.full((26, 1), npb.BALL_OFFSET)]),
                               np.zeros(3))
    radii = np.linalg.norm(hs.intersections, axis=1)
    assert radii.max() == pytest.approx(1.0, abs=1e-9)  # vertices on the unit sphere
    # the polygon's vertices are on the unit circle too
    angle = math.pi / npb.DISC_SIDES
    assert npb.DISC_OFFSET / math.cos(angle) == pytest.approx(1.0)


# --------------------------------------------------------------- terminal
def test_terminal_laws_decrease_the_terminal_values() -> None:
    w = weights()
    x = nm.pack_state([0.4, -0.3, 0.2], GOAL_R @ exp_so3([0.1, -0.05, 0.08]),
                      [0.1, 0.0, -0.1], [0.05, 0.02, -0.03])
    values = [terminal_values(x, np.zeros(3), GOAL_R, w)]
    for _ in range(100):
        u = terminal_wrench(x, np.zeros(3), GOAL_R, w, MODEL)
        x = nm.rk4_numpy(x, u, 0.02, M_T, M_INERTIA, G)
        values.append(terminal_values(x, np.zeros(3), GOAL_R, w))
    V = np.array(values)
    assert np.all(np.diff(V[:, 0]) <= 1e-12) and np.all(np.diff(V[:, 1]) <= 1e-12)
    assert V[-1, 0] < 0.2 * V[0, 0] and V[-1, 1] < 0.2 * V[0, 1]


def test_paper_sign_of_e_R_would_diverge() -> None:
    # Decision D1: with ē_R = ½(R_e − R_eᵀ)^∨, R_e = RᵀR_d (paper), ω = −k6 ē_R
    # increases ½tr(I − R_dᵀR); our e_R (Lee) decreases it.
    R_d = np.eye(3)
    R = exp_so3([0.3, 0.0, 0.0])
    R_e = R.T @ R_d
    e_paper = 0.5 * np.array([R_e[2, 1] - R_e[1, 2], R_e[0, 2] - R_e[2, 0],
                              R_e[1, 0] - R_e[0, 1]])
    e_ours = attitude_error_lee(R, R_d)
    np.testing.assert_allclose(e_paper, -e_ours)
    psi = lambda Rm: 0.5 * np.trace(np.eye(3) - R_d.T @ Rm)  # noqa: E731
    dt = 1e-3
    assert psi(R @ exp_so3(-dt * e_paper)) > psi(R)
    assert psi(R @ exp_so3(-dt * e_ours)) < psi(R)


def test_saturation_projects_each_factor() -> None:
    c = constraints()
    u = saturate_wrench(np.array([300.0, 0.0, -50.0, 0.0, 30.0, 0.0]), c)
    assert math.hypot(u[0], u[1]) == pytest.approx(c.force_h_radius_N)
    assert u[2] == c.force_z_max_N
    assert np.linalg.norm(u[3:]) == pytest.approx(c.torque_max_Nm)


# ------------------------------------------------------------------ solve
def test_cold_and_warm_solves(mpc: NominalMpc) -> None:
    mpc.reset()
    x = start_state()
    first = mpc.solve(x, GOAL, 0.0)
    assert first.success and first.fallback == "none" and first.extra["cold_start"]
    assert first.iterations >= 1 and first.solve_time_s > 0.0
    assert first.states.shape == (8, 18) and first.inputs.shape == (7, 6)
    np.testing.assert_allclose(first.states[0], x)
    x1 = nm.rk4_numpy(x, first.inputs[0], 0.1, M_T, M_INERTIA, G)
    second = mpc.solve(x1, GOAL, 0.1)
    assert second.success and not second.extra["cold_start"] and second.iterations == 1
    c = mpc.constraints
    for u in second.inputs:
        assert math.hypot(u[0], u[1]) <= c.force_h_radius_N + 1e-6
        assert c.force_z_min_N - 1e-9 <= u[2] <= c.force_z_max_N + 1e-9
        assert np.linalg.norm(u[3:]) <= c.torque_max_Nm + 1e-6


def test_nominal_closed_loop_reaches_goal_around_obstacle(mpc: NominalMpc) -> None:
    mpc.reset()
    x = start_state()
    c = mpc.constraints
    ob = c.obstacles[0]
    worst = {"clear": math.inf, "tilt_lo": math.inf, "tilt_hi": -math.inf, "rate": 0.0}
    for k in range(120):
        sol = mpc.solve(x, GOAL, 0.1 * k)
        assert sol.fallback == "none", sol.status
        x = nm.rk4_numpy(x, sol.inputs[0], 0.1, M_T, M_INERTIA, G)
        R = x[nm.ROT].reshape(3, 3)
        worst["clear"] = min(worst["clear"], np.linalg.norm(x[nm.POS] - ob.centre_m))
        worst["tilt_lo"] = min(worst["tilt_lo"], R[2, 2])
        worst["tilt_hi"] = max(worst["tilt_hi"], R[2, 2])
        worst["rate"] = max(worst["rate"], np.linalg.norm(x[nm.OMEGA]))
    R = x[nm.ROT].reshape(3, 3)
    assert np.linalg.norm(x[nm.POS]) < 0.05
    assert 0.5 * np.trace(np.eye(3) - GOAL_R.T @ R) < 1e-3
    assert sol.terminal_constraint_active
    # soft constraints: RTI keeps them to within a few thousandths
    assert worst["clear"] >= ob.radius_m + c.obstacle_inflation_m - 0.01
    assert worst["tilt_lo"] >= c.tilt_cos_min - 0.005
    assert worst["tilt_hi"] <= c.tilt_cos_max + 0.005
    assert worst["rate"] <= c.omega_max_rad_s + 0.06


def test_goal_change_needs_no_rebuild(mpc: NominalMpc) -> None:
    mpc.reset()
    backend = mpc.backend
    new_goal = LoadReference(np.array([0.5, -0.5, 0.3]), exp_so3([0.0, 0.0, 0.5]) @ GOAL_R)
    x = nm.pack_state(np.zeros(3), GOAL_R, np.zeros(3), np.zeros(3))
    for k in range(80):
        sol = mpc.solve(x, new_goal, 0.1 * k)
        x = nm.rk4_numpy(x, sol.inputs[0], 0.1, M_T, M_INERTIA, G)
    assert mpc.backend is backend
    assert np.linalg.norm(x[nm.POS] - new_goal.position_m) < 0.05
    R = x[nm.ROT].reshape(3, 3)
    assert 0.5 * np.trace(np.eye(3) - new_goal.rotation.T @ R) < 2e-3


# -------------------------------------------------------------- fallbacks
@contextmanager
def failing(mpc: NominalMpc) -> Iterator[None]:
    """Every solve inside the block fails (the back end wrapped, as the fault table does)."""
    backend = mpc.backend
    mpc.backend = FaultySolver(backend, overrun_cpu_s=0.0)
    mpc.backend.fault = "failure"
    try:
        yield
    finally:
        mpc.backend = backend


def test_fallback_sequence_on_injected_failures(mpc: NominalMpc) -> None:
    mpc.reset()
    x = start_state()
    with failing(mpc):
        cold = mpc.solve(x, GOAL, 0.0)
    assert cold.fallback == "terminal_controller" and not cold.success
    assert cold.status == "injected_failure"
    u_term = mpc.terminal_input(x, GOAL.position_m, GOAL.rotation)
    np.testing.assert_allclose(cold.inputs[0], u_term)

    ok = mpc.solve(x, GOAL, 0.1)
    assert ok.success and ok.fallback == "none"
    x = nm.rk4_numpy(x, ok.inputs[0], 0.1, M_T, M_INERTIA, G)
    with failing(mpc):
        shifted = mpc.solve(x, GOAL, 0.2)
        assert shifted.fallback == "shifted_previous"
        np.testing.assert_allclose(shifted.inputs[:-1], ok.inputs[1:], atol=1e-9)
        fallbacks = [shifted.fallback]
        for k in range(mpc.layout.horizon_steps):
            x = nm.rk4_numpy(x, shifted.inputs[0], 0.1, M_T, M_INERTIA, G)
            shifted = mpc.solve(x, GOAL, 0.3 + 0.1 * k)
            fallbacks.append(shifted.fallback)
    n = mpc.layout.horizon_steps
    assert fallbacks[: n - 1] == ["shifted_previous"] * (n - 1)
    assert fallbacks[n - 1:] == ["terminal_controller"] * (len(fallbacks) - n + 1)
    recovered = mpc.solve(x, GOAL, 2.0)
    assert recovered.fallback == "none"


def test_overrun_falls_back_to_shifted_plan() -> None:
    slow = NominalMpc(MODEL, constraints(), weights(), MpcConfig(time_budget_s=1e-9))
    x = start_state()
    first = slow.solve(x, GOAL, 0.0)
    assert first.fallback == "none"  # a cold start is exempt from the budget
    x1 = nm.rk4_numpy(x, first.inputs[0], 0.1, M_T, M_INERTIA, G)
    second = slow.solve(x1, GOAL, 0.1)
    assert second.fallback == "shifted_previous" and second.status == "overrun"
    np.testing.assert_allclose(second.inputs[:-1], first.inputs[1:], atol=1e-9)


# --------------------------------------------------------------- checking
def test_ipopt_backend_agrees_with_many_sqp_iterations() -> None:
    ipopt = NominalMpc(MODEL, constraints(), weights(),
                       MpcConfig(solver="ipopt", time_budget_s=math.inf))
    x = start_state()
    a = ipopt.solve(x, GOAL, 0.0)
    deep = NominalMpc(MODEL, constraints(), weights(),
                      MpcConfig(first_solve_iterations=150, time_budget_s=math.inf))
    b = deep.solve(x, GOAL, 0.0)
    assert a.success and b.success, (a.status, b.status)
    assert a.status == "Solve_Succeeded"
    # damped Gauss-Newton converges linearly: close, not identical, after 150 steps
    assert b.cost == pytest.approx(a.cost, rel=5e-3)
    np.testing.assert_allclose(b.inputs[0], a.inputs[0], atol=0.05 * np.abs(a.inputs[0]).max())


def test_cache_reuses_compiled_solver_and_keys_on_structure(mpc: NominalMpc) -> None:
    if not solver_cache.compiler_available():
        pytest.skip("no C compiler")
    again = NominalMpc(MODEL, constraints(), weights(), NO_BUDGET)
    assert again.backend.compiled and again.backend.was_cached
    other = NominalModel(M_T + 1.0, M_INERTIA, G)
    prob_a = npb.build_problem(npb.ProblemLayout(7, 1), M_T, M_INERTIA, G, 0.1)
    prob_b = npb.build_problem(npb.ProblemLayout(7, 1), other.m_t_kg, M_INERTIA, G, 0.1)
    import casadi as ca
    fa = ca.Function("f", [prob_a.w, prob_a.p], [prob_a.constraints])
    fb = ca.Function("f", [prob_b.w, prob_b.p], [prob_b.constraints])
    assert solver_cache.cache_key(fa)[0] != solver_cache.cache_key(fb)[0]


def test_horizon_20_builds_and_solves() -> None:
    long = NominalMpc(MODEL, constraints(), weights(),
                      MpcConfig(horizon_steps=20, codegen=False, time_budget_s=math.inf))
    x = start_state()
    for k in range(3):
        sol = long.solve(x, GOAL, 0.1 * k)
        assert sol.success and sol.states.shape == (21, 18), sol.status
        x = nm.rk4_numpy(x, sol.inputs[0], 0.1, M_T, M_INERTIA, G)


# --------------------------------------------------------------- bad input
@pytest.mark.parametrize("state, field", [
    (nm.pack_state(P0, np.eye(3), np.zeros(3), np.zeros(3)), "rotation"),
    (nm.pack_state(P0, GOAL_R, np.zeros(3), [0.0, 0.0, 2.0]), "angular_velocity_rad_s"),
    (nm.pack_state(P0 / 2, GOAL_R, np.zeros(3), np.zeros(3)), "position_m"),
])
def test_inadmissible_states_raise(mpc: NominalMpc, state: np.ndarray, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        mpc.check_admissible(state, "load_state")


@pytest.mark.parametrize("kwargs, match", [
    ({"tilt_cos_min": 0.9}, "tilt band"),
    ({"force_h_radius_N": -1.0}, "force_h_radius_N"),
    ({"force_z_min_N": 0.0}, "force_z_min_N"),
    ({"eps_r": 0.0}, "eps_r"),
])
def test_constraint_validation(kwargs: dict, match: str) -> None:
    base = dict(tilt_cos_min=0.81, tilt_cos_max=0.84, omega_max_rad_s=0.9,
                force_h_centre_N=np.zeros(2), force_h_radius_N=72.0, force_z_min_N=-103.0,
                force_z_max_N=-87.0, torque_max_Nm=8.0, eps_r=0.05, eps_t=0.3)
    base.update(kwargs)
    with pytest.raises(ValueError, match=match):
        MpcConstraints(**base)


def test_config_validation_and_obstacle_slots(mpc: NominalMpc) -> None:
    with pytest.raises(ValueError, match="solver"):
        MpcConfig(solver="acados")
    with pytest.raises(ValueError, match="horizon_steps"):
        MpcConfig(horizon_steps=0)
    two = constraints((Obstacle(P0 / 2, 1.5), Obstacle(np.ones(3), 0.5)))
    with pytest.raises(ValueError, match="obstacle_slots"):
        mpc.set_constraints(two)


def test_numeric_terminal_values_equal_the_transcriptions_symbolic_ones() -> None:
    """V_r, V_t of the terminal constraint in the NLP are the ones the warm start and fallbacks evaluate."""
    import casadi as ca
    w = weights()
    rng = np.random.default_rng(SEED)
    for _ in range(20):
        R, R_d = random_rotation(rng), random_rotation(rng)
        p, p_d, v, om = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3), rng.normal(size=3) * 0.5
        x = nm.pack_state(p, R, v, om)
        prm = {"R_d": ca.DM(R_d), "p_d": ca.DM(p_d), **{k: ca.DM(getattr(w, k)) for k in ("k6", "k8", "h11",
                                                                                           "h21", "h22")}}
        V_r_sym, V_t_sym = npb.terminal_values(ca.DM(x), prm)
        V_r, V_t = terminal_values(x, p_d, R_d, w)
        assert V_r == pytest.approx(float(V_r_sym), rel=1e-12, abs=1e-14)
        assert V_t == pytest.approx(float(V_t_sym), rel=1e-12, abs=1e-14)


def test_symbolic_attitude_error_is_lee_sign() -> None:
    import casadi as ca
    from mavts_controller.so3 import attitude_error
    rng = np.random.default_rng(SEED)
    R_s, Rd_s = ca.SX.sym("R", 3, 3), ca.SX.sym("Rd", 3, 3)
    f = ca.Function("e", [R_s, Rd_s], [nm.attitude_error_sx(R_s, Rd_s)])
    for _ in range(10):
        R, Rd = random_rotation(rng), random_rotation(rng)
        np.testing.assert_allclose(np.ravel(f(R, Rd).full()), -attitude_error(R, Rd), atol=1e-12)
        np.testing.assert_allclose(attitude_error_lee(R, Rd), -attitude_error(R, Rd), atol=1e-12)


def test_a_cold_start_outside_the_tilt_band_enters_it_gradually() -> None:
    """D3b: the band is shifted to hold the start at its edge and slides back within tilt_entry_s."""
    entry = NominalMpc(MODEL, constraints(), weights(), MpcConfig(time_budget_s=math.inf, tilt_entry_s=1.0))
    plain = NominalMpc(MODEL, constraints(), weights(), NO_BUDGET)
    tilt0 = float(R_START[2, 2])
    assert tilt0 > 0.84  # the paper's start lies above the nominal band
    entered = entry.solve(start_state(), GOAL, 5.0)
    above = tilt0 - 0.84
    assert entry.tilt_band(5.0) == pytest.approx((0.81 + above, tilt0))
    assert entry.tilt_band(5.5) == pytest.approx((0.81 + 0.5 * above, 0.84 + 0.5 * above))
    assert entry.tilt_band(6.0) == pytest.approx((0.81, 0.84))
    assert entry.tilt_band(9.0) == pytest.approx((0.81, 0.84))
    plain.solve(start_state(), GOAL, 5.0)
    assert plain.tilt_band(5.0) == pytest.approx((0.81, 0.84))  # tilt_entry_s = 0: the nominal band at once
    # the plan keeps the shifted band without slack, on both edges: it leaves the start no faster than the
    # band slides (its effect in closed loop: docs/nmpc.md D3b, measured over the campaign)
    assert np.max(entered.slacks[:, 0]) < 1e-6
    tilts = entered.states[:, nm.ROT][:, 8]
    assert np.all(tilts <= tilt0 + 1e-6) and np.all(tilts >= 0.81 + above - 1e-6)
    entry.reset()
    assert entry.tilt_band(5.0) == pytest.approx((0.81, 0.84))
    # tilt_entry_edges "near": only the start's edge widens, the far one stays (what D3b argues against)
    near = NominalMpc(MODEL, constraints(), weights(),
                      MpcConfig(time_budget_s=math.inf, tilt_entry_s=1.0, tilt_entry_edges="near"))
    near.solve(start_state(), GOAL, 5.0)
    assert near.tilt_band(5.0) == pytest.approx((0.81, tilt0))
    assert near.tilt_band(5.5) == pytest.approx((0.81, 0.84 + 0.5 * above))
    with pytest.raises(ValueError, match="tilt_entry_s"):
        MpcConfig(tilt_entry_s=-1.0)
    with pytest.raises(ValueError, match="tilt_entry_edges must be one of"):
        MpcConfig(tilt_entry_edges="far")


@pytest.mark.parametrize("clock, overrun", [("wall", True), ("cpu", False)])
def test_time_budget_on_wall_or_cpu_clock(clock: str, overrun: bool) -> None:
    """A solve preempted for 50 ms (no CPU used) overruns a 10 ms wall budget, not a CPU one."""
    import time as time_module
    m = NominalMpc(MODEL, constraints(), weights(), MpcConfig(time_budget_s=0.01, budget_clock=clock))
    m.solve(start_state(), GOAL, 0.0)  # cold start: exempt from the budget
    solve = m.backend.solve

    def preempted(*args, **kwargs):
        time_module.sleep(0.05)
        return solve(*args, **kwargs)

    m.backend.solve = preempted
    shifted = m.solve(start_state(), GOAL, 0.1)
    assert (shifted.fallback != "none") is overrun, (shifted.status, shifted.fallback)
    with pytest.raises(ValueError, match="budget_clock"):
        MpcConfig(budget_clock="gps")

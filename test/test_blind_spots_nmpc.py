"""The NMPC's acceptance logic: what it adopts, what it imposes, what it reports.

It never adopts a plan with a NaN or an infinity, whichever element and whichever start; it
imposes Ω_r × Ω_t exactly when the candidate's x̄_N lies in 0.999·Ω (closed); its warm-start
candidate is (E.1) with the slacks shifted along; its time budget is inclusive; its
admissibility check uses closed bounds. Most tests hand the controller a scripted back end
and a crafted candidate plan instead of solving, so they run in milliseconds.
"""
from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
from mavts_controller.mpc import model as nm
from mavts_controller.mpc import nominal_mpc as nominal_mpc_module
from mavts_controller.mpc import problem as npb
from mavts_controller.mpc.nominal_mpc import INACTIVE_TERMINAL_LEVEL, TERMINAL_ENTRY_MARGIN, NominalMpc
from mavts_controller.mpc.solver import BackendResult
from mavts_controller.mpc.terminal import terminal_values
from mavts_controller.mpc.types import Obstacle
from mavts_controller.state import LoadReference
from support.scopes import shared_scope
from test_nmpc import GOAL, MODEL, NO_BUDGET, R_START, constraints, start_state, weights


class CorruptingBackend:
    """The real back end, whose answers claim success with ``value`` written at ``index`` while armed."""

    def __init__(self, backend: object, value: float, index: int) -> None:
        self.backend, self.value, self.index, self.armed = backend, value, index, True

    def __getattr__(self, name: str) -> object:
        return getattr(self.backend, name)

    def solve(self, *args: object) -> BackendResult:
        result = self.backend.solve(*args)
        if not self.armed:
            return result
        w = np.array(result.w, dtype=float)
        w[self.index] = self.value
        return BackendResult(w, True, "converged", result.iterations, result.cost)


@pytest.fixture(scope=shared_scope)
def mpc() -> NominalMpc:
    return NominalMpc(MODEL, constraints(), weights(), NO_BUDGET)


def corrupt(mpc: NominalMpc, value: float, index: int) -> CorruptingBackend:
    mpc.backend = CorruptingBackend(getattr(mpc.backend, "backend", mpc.backend), value, index)
    return mpc.backend


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("where", ["first", "last"])
def test_a_cold_start_with_one_bad_element_falls_back_to_the_terminal_law(mpc: NominalMpc, value: float,
                                                                          where: str) -> None:
    mpc.reset()
    # "first": the element right after x_0 (x_0 itself is overwritten by the measured state on adoption)
    backend = corrupt(mpc, value, -1 if where == "last" else mpc.layout.x_index(0).stop)
    x = start_state()
    try:
        sol = mpc.solve(x, GOAL, 0.0)
    finally:
        backend.armed = False
    assert not sol.success and sol.status == "non_finite_solution" and sol.fallback == "terminal_controller"
    assert np.isfinite(sol.states).all() and np.isfinite(sol.inputs).all()
    np.testing.assert_allclose(sol.inputs[0], mpc.terminal_input(x, GOAL.position_m, GOAL.rotation), atol=1e-9)
    assert sol.extra["failures_in_row"] == 1


def test_a_warm_solve_with_a_nan_keeps_the_shifted_previous_plan(mpc: NominalMpc) -> None:
    mpc.reset()
    backend = corrupt(mpc, math.nan, -1)
    backend.armed = False
    x = start_state()
    good = mpc.solve(x, GOAL, 0.0)
    assert good.success and good.fallback == "none"
    x1 = nm.rk4_numpy(x, good.inputs[0], 0.1, MODEL.m_t_kg, np.asarray(MODEL.M_t_kg_m2), MODEL.gravity_m_s2)
    backend.armed = True
    try:
        bad = mpc.solve(x1, GOAL, 0.1)
    finally:
        backend.armed = False
    assert not bad.success and bad.status == "non_finite_solution" and bad.fallback == "shifted_previous"
    np.testing.assert_allclose(bad.inputs[:-1], good.inputs[1:], atol=1e-9)
    assert np.isfinite(bad.states).all() and np.isfinite(bad.slacks).all()
    recovered = mpc.solve(x1, GOAL, 0.2)
    assert recovered.success and recovered.fallback == "none" and recovered.extra["failures_in_row"] == 0


def test_admissibility_uses_the_inflated_obstacle_and_closed_bounds(mpc: NominalMpc) -> None:
    """A start inside radius + inflation is refused even outside the bare sphere; the band and rate bound are closed."""
    c = mpc.constraints
    ob = c.obstacles[0]
    R = nm.rotation_of(start_state())
    lo, hi = c.tilt_cos_min, c.tilt_cos_max
    direction = np.array([1.0, 0.0, 0.0])
    between = ob.centre_m + (ob.radius_m + 0.5 * c.obstacle_inflation_m) * direction
    with pytest.raises(ValueError, match=r"x0.position_m: distance .* bound > "):
        mpc.check_admissible(nm.pack_state(between, R, np.zeros(3), np.zeros(3)), "x0", tilt_band=(-1.0, 1.0))
    on_surface = ob.centre_m + (ob.radius_m + c.obstacle_inflation_m - 1e-9) * direction
    with pytest.raises(ValueError, match="obstacle 0"):
        mpc.check_admissible(nm.pack_state(on_surface, R, np.zeros(3), np.zeros(3)), "x0", tilt_band=(-1.0, 1.0))
    clear = ob.centre_m + (ob.radius_m + c.obstacle_inflation_m + 1e-6) * direction
    level_in_band = np.array([[1.0, 0.0, 0.0], [0.0, lo, -math.sqrt(1 - lo * lo)], [0.0, math.sqrt(1 - lo * lo), lo]])
    mpc.check_admissible(nm.pack_state(clear, level_in_band, np.zeros(3), np.zeros(3)), "x0")  # tilt on lo
    top = np.array([[1.0, 0.0, 0.0], [0.0, hi, -math.sqrt(1 - hi * hi)], [0.0, math.sqrt(1 - hi * hi), hi]])
    on_rate = np.array([0.0, 0.0, c.omega_max_rad_s])
    mpc.check_admissible(nm.pack_state(clear, top, np.zeros(3), on_rate), "x0")  # tilt on hi, |omega| on its bound
    with pytest.raises(ValueError, match=r"x0.angular_velocity_rad_s: \|omega\|"):
        mpc.check_admissible(nm.pack_state(clear, top, np.zeros(3), on_rate * 1.001), "x0")
    mpc.check_admissible(nm.pack_state(clear, top, np.zeros(3), on_rate * 1.5), "x0",
                         omega_max_rad_s=1.5 * c.omega_max_rad_s)
    with pytest.raises(ValueError, match="x0.rotation: tilt"):
        mpc.check_admissible(nm.pack_state(clear, top, np.zeros(3), np.zeros(3)), "x0", tilt_band=(lo, hi - 1e-3))


# ------------------------------------------------------------------ scripted back end, crafted plans
class ScriptedBackend:
    """Stands in for the solver: records each parameter vector and answers ``w`` (default: the guess)."""

    def __init__(self, success: bool = True, w: np.ndarray | None = None) -> None:
        self.success, self.w, self.parameters = success, w, []

    def solve(self, guess: np.ndarray, p: np.ndarray, lbw: np.ndarray, ubw: np.ndarray, iterations: int,
              budget: float) -> BackendResult:
        self.parameters.append(np.array(p, dtype=float))
        w = np.array(guess, dtype=float) if self.w is None else self.w
        return BackendResult(w, self.success, "converged" if self.success else "max_iterations", 1, 0.0, 0.0,
                             self.success)


@pytest.fixture
def scripted(mpc: NominalMpc, monkeypatch: pytest.MonkeyPatch) -> ScriptedBackend:
    """``mpc`` with a scripted back end (restored, with the plan forgotten, after the test)."""
    mpc.reset()
    backend = ScriptedBackend()
    monkeypatch.setattr(mpc, "backend", backend)
    yield backend
    mpc.reset()


LEVEL = np.eye(3)
AT_ORIGIN = LoadReference(np.zeros(3), LEVEL)  # goal: origin, level (so V_r, V_t are exact sums of squares)
INPUT_INSIDE = np.array([1.0, -2.0, -95.0, 0.5, -0.5, 0.25])  # inside Ū of test_nmpc.constraints()


def at_origin(v: object = (0.0, 0.0, 0.0), w: object = (0.0, 0.0, 0.0), R: np.ndarray = LEVEL) -> np.ndarray:
    return nm.pack_state(np.zeros(3), R, np.asarray(v, float), np.asarray(w, float))


def crafted_plan(mpc: NominalMpc, states: list[np.ndarray], inputs: np.ndarray | None = None,
                 slacks: np.ndarray | None = None) -> np.ndarray:
    """Decision vector with x_k = states[k], u_k = inputs[k] (default INPUT_INSIDE) and the stage slacks."""
    L = mpc.layout
    w = np.zeros(L.n_w)
    for k, x in enumerate(states):
        w[L.x_index(k)] = x
    for k in range(L.horizon_steps):
        u = L.u_index(k)
        w[u.start:u.start + nm.INPUT_DIM] = INPUT_INSIDE if inputs is None else inputs[k]
        if slacks is not None:
            w[u.start + nm.INPUT_DIM:u.stop] = slacks[k]
    return w


def bound_parameter(mpc: NominalMpc, p: np.ndarray, name: str) -> float:
    """Entry ``name`` of BOUND_NAMES in a parameter vector (after p_d, R_d and 4 numbers per obstacle)."""
    return float(p[3 + 9 + 4 * mpc.layout.n_obstacles + npb.BOUND_NAMES.index(name)])


def on_the_level(V: object, target: float, vary: str) -> np.ndarray:
    """A state at the origin, level, whose V (V_r or V_t) equals ``target`` exactly in floating point.

    ``vary`` is "w" (angular velocity) or "v" (velocity): a speed near sqrt(2 target) nudged by units in
    the last place (with a small second component to choose among) until the value lands on ``target``.
    """
    for second in np.linspace(0.0, 0.1, 11):
        s = math.sqrt(2.0 * target - second ** 2)
        for _ in range(8):
            x = at_origin(**{vary: (s, second, 0.0)})
            value = V(x)
            if value == target:
                return x
            s = float(np.nextafter(s, math.inf if value < target else -math.inf))
    raise AssertionError("no state on that level found")


def values(x: np.ndarray) -> tuple[float, float]:
    return terminal_values(x, np.zeros(3), LEVEL, weights())


def x_N_cases() -> list[tuple[str, np.ndarray, bool]]:
    c = constraints()
    rotated = at_origin(R=R_START)  # about 0.5 rad from level: V_r = 1 - cos > eps_r, V_t = 0
    return [
        ("at the goal", at_origin(), True),
        ("on the rim of 0.999 Omega_r", on_the_level(lambda x: values(x)[0], TERMINAL_ENTRY_MARGIN * c.eps_r, "w"),
         True),
        ("on the rim of 0.999 Omega_t",
         on_the_level(lambda x: values(x)[1], TERMINAL_ENTRY_MARGIN * c.eps_t ** 2, "v"), True),
        ("rotated away", rotated, False),
        ("moving at 0.8 m/s", at_origin(v=(0.8, 0.0, 0.0)), False),  # V_t = 0.32 > eps_t^2 = 0.09
    ]


X_N_CASE_NAMES = ("at the goal", "on the rim of 0.999 Omega_r", "on the rim of 0.999 Omega_t", "rotated away",
                  "moving at 0.8 m/s")


@pytest.mark.parametrize("case", range(5), ids=X_N_CASE_NAMES)
def test_omega_is_imposed_exactly_when_the_candidates_x_N_is_in_0999_omega(
        mpc: NominalMpc, scripted: ScriptedBackend, monkeypatch: pytest.MonkeyPatch, case: int) -> None:
    """Ω_r × Ω_t (V_r <= eps_r, V_t <= eps_t², Props. 3-4) is imposed when the candidate's last state is in
    0.999·Ω, rim included, whatever the states before it; the solver then gets eps_r and eps_t², otherwise
    the never-binding level."""
    name, x_N, inside = x_N_cases()[case]
    assert name == X_N_CASE_NAMES[case]
    c = mpc.constraints
    V_r, V_t = values(x_N)
    assert (V_r <= 0.999 * c.eps_r and V_t <= 0.999 * c.eps_t ** 2) is inside, name
    # the states before x_N are on the other side of the rim
    other = start_state() if inside else at_origin()
    N = mpc.layout.horizon_steps
    w = crafted_plan(mpc, [other] * N + [x_N])
    monkeypatch.setattr(mpc, "_candidate", lambda x0, p_d, R_d: w.copy())
    sol = mpc.solve(other, AT_ORIGIN, 0.0)
    assert sol.success and sol.terminal_constraint_active is inside
    p = scripted.parameters[-1]
    assert bound_parameter(mpc, p, "eps_r") == (c.eps_r if inside else INACTIVE_TERMINAL_LEVEL)
    assert bound_parameter(mpc, p, "eps_t_sq") == pytest.approx(c.eps_t ** 2 if inside else INACTIVE_TERMINAL_LEVEL)


def test_a_reference_position_given_as_a_column_is_the_same_goal(
        mpc: NominalMpc, scripted: ScriptedBackend, monkeypatch: pytest.MonkeyPatch) -> None:
    """A reference object whose position_m is a (3, 1) column (anything with position_m and rotation is
    accepted) yields the same parameters and the same terminal decision as the flat (3,) one."""
    N = mpc.layout.horizon_steps
    w = crafted_plan(mpc, [start_state()] * N + [at_origin()])
    monkeypatch.setattr(mpc, "_candidate", lambda x0, p_d, R_d: w.copy())
    p_d = np.array([0.25, -0.5, 0.125])
    flat = mpc.solve(start_state(), SimpleNamespace(position_m=p_d, rotation=LEVEL), 0.0)
    column = mpc.solve(start_state(), SimpleNamespace(position_m=p_d.reshape(3, 1), rotation=LEVEL), 0.1)
    np.testing.assert_array_equal(scripted.parameters[1], scripted.parameters[0])
    np.testing.assert_array_equal(scripted.parameters[0][:3], p_d)
    assert column.terminal_constraint_active == flat.terminal_constraint_active


def test_the_solver_gets_the_shifted_tilt_band_after_a_cold_start_outside_it(
        mpc: NominalMpc, scripted: ScriptedBackend, monkeypatch: pytest.MonkeyPatch) -> None:
    """D3b: the paper's start (e3ᵀR0e3 = 0.8442) lies above the nominal band [0.81, 0.84]; with
    tilt_entry_s = 1 s the band handed to the solver is shifted up to hold it on its upper edge at the
    start and has slid halfway back after 0.5 s, both edges."""
    monkeypatch.setattr(mpc, "config", dataclasses.replace(mpc.config, tilt_entry_s=1.0))
    tilt0 = float(R_START[2, 2])
    assert tilt0 > 0.84
    mpc.solve(start_state(), GOAL, 5.0)
    mpc.solve(start_state(), GOAL, 5.5)
    first, later = scripted.parameters
    above = tilt0 - 0.84
    assert (bound_parameter(mpc, first, "tilt_lo"), bound_parameter(mpc, first, "tilt_hi")) == pytest.approx(
        (0.81 + above, tilt0), abs=1e-12)
    assert (bound_parameter(mpc, later, "tilt_lo"), bound_parameter(mpc, later, "tilt_hi")) == pytest.approx(
        (0.81 + 0.5 * above, 0.84 + 0.5 * above), abs=1e-12)


class FakeClock:
    """``time`` as nominal_mpc sees it: perf_counter and thread_time read from scripted lists [s]."""

    def __init__(self, wall: list[float], cpu: list[float]) -> None:
        self.wall, self.cpu = list(wall), list(cpu)

    def perf_counter(self) -> float:
        return self.wall.pop(0)

    def thread_time(self) -> float:
        return self.cpu.pop(0)


ULP_OVER = float(np.nextafter(1.0625, 2.0))


@pytest.mark.parametrize("clock, wall, cpu, accepted", [
    ("wall", [1.0, 1.0625], [2.0, 2.125], True),    # 0.0625 s wall on a 0.0625 s budget: not over it
    ("wall", [1.0, ULP_OVER], [2.0, 2.0], False),   # one unit in the last place over
    ("cpu", [1.0, 1.5], [1.0, 1.0625], True),        # 0.5 s wall does not count on the CPU clock
    ("cpu", [1.0, 1.0], [1.0, ULP_OVER], False),
])
def test_the_time_budget_is_inclusive_and_the_times_are_reported(
        mpc: NominalMpc, scripted: ScriptedBackend, monkeypatch: pytest.MonkeyPatch, clock: str,
        wall: list[float], cpu: list[float], accepted: bool) -> None:
    """A warm solve is an overrun when it takes longer than budget_s (0.0625 s here) on the chosen clock, not
    when it takes exactly that; the reported solve_time_s and extra["solve_cpu_time_s"] are the two clocks'
    differences across the solve, and t_s is the sample time handed in, as a float."""
    monkeypatch.setattr(mpc, "config", dataclasses.replace(mpc.config, time_budget_s=0.0625, budget_clock=clock))
    w = crafted_plan(mpc, [start_state()] * (mpc.layout.horizon_steps + 1))
    monkeypatch.setattr(mpc, "_candidate", lambda x0, p_d, R_d: w.copy())
    fake = FakeClock(wall, cpu)
    monkeypatch.setattr(nominal_mpc_module, "time", fake)
    sol = mpc.solve(start_state(), GOAL, 3)
    assert not fake.wall and not fake.cpu, "each clock is read once before and once after the solve"
    assert sol.success is accepted and sol.fallback == ("none" if accepted else "shifted_previous")
    assert sol.status == ("converged" if accepted else "overrun")
    assert sol.solve_time_s == wall[1] - wall[0]
    assert sol.extra["solve_cpu_time_s"] == cpu[1] - cpu[0]
    assert sol.t_s == 3.0 and isinstance(sol.t_s, float)


def test_an_answer_in_integers_is_adopted_as_floats_with_the_measured_x0(
        mpc: NominalMpc, scripted: ScriptedBackend) -> None:
    """A back end answering with an integer array (a stand-in's np.zeros(n, int)) is adopted as a float plan
    whose x̄_0 is the measured state exactly (not truncated)."""
    scripted.w = np.zeros(mpc.layout.n_w, dtype=int)
    x = start_state()
    sol = mpc.solve(x, GOAL, 0.0)
    assert sol.success and sol.states.dtype == np.float64
    np.testing.assert_array_equal(sol.states[0], x)


def test_the_candidate_shifts_inputs_and_slacks_and_clears_the_terminal_slacks(
        mpc: NominalMpc, scripted: ScriptedBackend) -> None:
    """(E.1): after a failed warm solve the shifted previous plan is kept: u_k = previous u_(k+1), the last
    input the terminal law at x_(N-1), states rolled out from the measured x_0; stage slacks shift along,
    the last stage's are zero, and the terminal-set slacks (which exist at the last stage only) are zero."""
    L = mpc.layout
    N = L.horizon_steps
    rng = np.random.default_rng(11)
    inputs = INPUT_INSIDE + rng.uniform(-0.5, 0.5, (N, nm.INPUT_DIM))
    slacks = rng.uniform(0.1, 1.0, (N, L.nu - nm.INPUT_DIM))
    terminal = [L.s_term_r - nm.INPUT_DIM, L.s_term_t - nm.INPUT_DIM]
    slacks[:-1, terminal] = 0.0  # the previous plan had terminal slacks at its last stage only
    x = start_state()
    mpc._plan = crafted_plan(mpc, [x] * (N + 1), inputs, slacks)
    scripted.success = False
    sol = mpc.solve(x, GOAL, 0.1)
    assert not sol.success and sol.fallback == "shifted_previous"
    np.testing.assert_allclose(sol.inputs[:-1], inputs[1:], rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(sol.inputs[-1], mpc.terminal_input(sol.states[-2], GOAL.position_m, GOAL.rotation),
                               atol=1e-9)
    np.testing.assert_array_equal(sol.states[0], x)
    for k in range(N):
        step = nm.rk4_numpy(sol.states[k], sol.inputs[k], mpc.config.sample_s, MODEL.m_t_kg,
                            np.asarray(MODEL.M_t_kg_m2), MODEL.gravity_m_s2)
        np.testing.assert_allclose(sol.states[k + 1], step, atol=1e-9)
    expected = np.vstack([slacks[1:], np.zeros((1, slacks.shape[1]))])
    expected[:, terminal] = 0.0
    np.testing.assert_array_equal(sol.slacks, expected)


def test_a_state_on_the_inflated_sphere_is_refused(mpc: NominalMpc, monkeypatch: pytest.MonkeyPatch) -> None:
    """Remark 3: the nominal must stay strictly outside radius + inflation (1.5 + 0.25 m about (1, 2, 3) m);
    a position exactly 1.75 m from the centre is refused, one 1.75 m + 1 µm away is not."""
    c = dataclasses.replace(mpc.constraints, obstacles=(Obstacle(np.array([1.0, 2.0, 3.0]), 1.5),),
                            obstacle_inflation_m=0.25)
    monkeypatch.setattr(mpc, "constraints", c)
    R = nm.rotation_of(start_state())
    with pytest.raises(ValueError, match=r"x0.position_m: distance 1.750 m to obstacle 0 .* bound > 1.750 m"):
        mpc.check_admissible(nm.pack_state([2.75, 2.0, 3.0], R, np.zeros(3), np.zeros(3)), "x0",
                             tilt_band=(-1.0, 1.0))
    mpc.check_admissible(nm.pack_state([2.750001, 2.0, 3.0], R, np.zeros(3), np.zeros(3)), "x0",
                         tilt_band=(-1.0, 1.0))


class RecordingBackend(ScriptedBackend):
    """A scripted back end that also records the time budget [s] each solve is given, and answers with a
    stated convergence record (converged flag, step norm ‖Δw‖∞)."""

    def __init__(self, converged: bool, step_norm: float) -> None:
        super().__init__()
        self.budgets: list[float] = []
        self.converged, self.step_norm = converged, step_norm

    def solve(self, guess, p, lbw, ubw, iterations, budget) -> BackendResult:
        self.budgets.append(budget)
        w = super().solve(guess, p, lbw, ubw, iterations, budget).w
        return BackendResult(w, True, "converged", 3, 0.0, self.step_norm, self.converged)


@pytest.mark.parametrize("converged, step_norm", [(True, 4e-4), (False, 0.25)])
def test_the_cold_start_has_no_budget_and_the_status_reports_convergence(
        mpc: NominalMpc, monkeypatch: pytest.MonkeyPatch, converged: bool, step_norm: float) -> None:
    """The cold start (initialisation) iterates without a time budget; every warm solve gets budget_s (0.0625 s
    here). Each solution's extra carries the back end's converged flag, its step norm and the configured step
    tolerance, which the controller status reports."""
    mpc.reset()
    backend = RecordingBackend(converged, step_norm)
    monkeypatch.setattr(mpc, "backend", backend)
    monkeypatch.setattr(mpc, "config", dataclasses.replace(mpc.config, time_budget_s=0.0625))
    try:
        solutions = [mpc.solve(start_state(), GOAL, t) for t in (0.0, 0.1)]
    finally:
        mpc.reset()
    assert backend.budgets == [math.inf, 0.0625]
    for sol in solutions:
        assert sol.extra["converged"] is converged
        assert sol.extra["step_norm"] == step_norm
        assert sol.extra["step_tolerance"] == mpc.config.step_tolerance

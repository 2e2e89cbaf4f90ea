"""Algorithm 1 of the paper as one object: ``TubeMpcController``.

``step(load_state, vehicle_states, reference, t_s)`` runs

* at the MPC samples t_k = t_0 + kδt: the nominal NMPC (42) from the nominal
  state ζ̄(t_k) (initialised ζ̄(0) = ζ(0), the measured state, then carried
  along the nominal trajectory, Algorithm 1 step 8);
* at every call: the nominal point ζ̄(t), ū(t) at the call time, the
  ancillary feedback (32)-(34) (``feedback``), the allocation to thrust
  vectors and the attitude/thrust commands (45)-(46) (``allocation``).

The nominal between samples is the exact solution of the nominal dynamics
(21) under the MPC's zero-order-hold input ū(t_k + jδt) started from ζ̄(t_k)
(RK4 over the elapsed time), i.e. the MPC's predicted trajectory in
continuous time rather than a linear interpolation of its knots, so ζ̄(t)
always satisfies (21) (the tube argument of Prop. 2 needs that).

For a ROS node, the split API ``solve_mpc`` (MPC thread) and ``feedback``
(feedback timer) hand the nominal plan over atomically: a new plan replaces
the old one under a lock, and a late solve never blocks ``feedback``, which
keeps following the latest plan (up to its horizon, then the terminal law).
Nothing depends on wall-clock time except the measured solve time.

The per-tick numbers (the nominal between samples, its ω̄̇ and the ancillary law)
and the knots of a new plan come from small CasADi Functions, compiled to C when
the MPC's ``codegen`` is on, called through their buffers: the same formulas as
the numpy ones of ``nmpc_model`` and ``feedback``, ~10x cheaper per tick.
"""

from __future__ import annotations

import math
import subprocess
import threading
import time
from collections.abc import Sequence
from dataclasses import replace

import casadi as ca
import numpy as np

from mavts_controller import solver_cache
from mavts_controller.airframe import Airframe, Gains, build_system_model
from mavts_controller.algorithm_output import ControlDiagnostics, ControlOutput, NominalPlan, VehicleFault, build_output
from mavts_controller.allocation import Allocator
from mavts_controller.feedback import NominalPoint, ancillary_wrench_sx
from mavts_controller.mpc import configure
from mavts_controller.mpc import model as nm
from mavts_controller.mpc.nominal_mpc import NominalMpc, state_vector
from mavts_controller.mpc.types import MpcConfig, MpcSolution, NominalModel, Obstacle
from mavts_controller.so3 import project_to_so3
from mavts_controller.solver_cache import BufferedCall
from mavts_controller.state import LoadReference, LoadState, VehicleState
from mavts_controller.terminal import terminal_levels
from mavts_controller.tube import compute_tube
from mavts_controller.vehicle_health import HealthSettings, VehicleFailure, VehicleHealthMonitor
from mavts_controller.vehicle_loss import DEFAULT_FRACTIONS, LossConfiguration, loss_configurations, select
from mavts_controller.wrench_set import admissible_wrench_set

SAMPLE_TIME_TOLERANCE_S = 1e-9
"""A call at t_s ≥ t_next − this solves the MPC (float round-off of k·δt)."""
POLAR_ITERATIONS = 3
"""Newton steps X ← ½(X + X⁻ᵀ) that put an RK4 knot back on SO(3) (its polar factor, the
nearest rotation): quadratic, so a drift of 1e-4 is at rounding after three."""

__all__ = ["TubeMpcController", "NominalPlan", "ControlOutput", "ControlDiagnostics"]


class TubeMpcController:
    """Hierarchical tube-based MPC, outer loop of Algorithm 1.

    Parameters
    ----------
    airframe : Airframe
        Geometry, masses, limits, gains, ``mpc`` section.
    obstacles : sequence of Obstacle
        Spherical obstacles (physical radii; the position tube is added).
    mpc_config : MpcConfig, optional
        Overrides the airframe's ``mpc`` section (horizon, solver, ...).

    Raises
    ------
    ValueError
        From the tube (Prop. 2 gain conditions), the wrench set or the
        settings; and from the first ``step``/``solve_mpc`` when the initial
        or goal state is outside the admissible set.
    """

    def __init__(self, airframe: Airframe, obstacles: Sequence[Obstacle] = (),
                 mpc_config: MpcConfig | None = None) -> None:
        self.airframe = airframe
        self.model = build_system_model(airframe)
        self.wrench_set = admissible_wrench_set(self.model, airframe)
        self.tube = compute_tube(self.model, airframe, self.wrench_set)
        self.tightened = configure.tightened_numbers(self.model, airframe, self.wrench_set,
                                                     self.tube)
        self.weights = configure.mpc_weights(airframe)
        self.nominal_model = configure.nominal_model(self.model)
        config = mpc_config if mpc_config is not None else configure.mpc_config(airframe)
        obstacles = tuple(obstacles)
        if config.obstacle_slots < len(obstacles):
            config = replace(config, obstacle_slots=len(obstacles))
        eps_r, eps_t = terminal_levels(self.model, airframe, self.wrench_set, self.tube,
                                       self.tightened, self.weights)
        self.constraints = configure.mpc_constraints(airframe, self.tightened, eps_r, eps_t,
                                                     obstacles)
        self.mpc = NominalMpc(self.nominal_model, self.constraints, self.weights, config)
        self.allocator = Allocator(self.model, airframe, self.wrench_set)
        self.health: VehicleHealthMonitor | None = None  # watching the vehicles: prepare_vehicle_loss()
        self.loss_configurations: dict[tuple[int, float], LossConfiguration] = {}
        self.vehicle_fault: VehicleFault | None = None
        self.unhandled_failures: list[VehicleFailure] = []  # confirmed, but no configuration to switch to
        self.compile_errors: list[str] = []  # compiled nominal Functions that run in CasADi's VM instead
        m = self.nominal_model
        self._knot = self._buffered(knot_function(m, config.sample_s), config.codegen)
        self._flow = self._buffered(flow_function(m), config.codegen)
        self._feedback_law = self._buffered(
            nominal_feedback_function(m, self.model.M_t_kg_m2, airframe.gains), config.codegen)
        self._lock = threading.Lock()
        self._plan: NominalPlan | None = None
        self._reference: LoadReference | None = None
        self._next_sample_s = -math.inf
        self._last_commands: tuple[float, list] | None = None
        self._tail: tuple | None = None  # (plan, whole δt steps past its horizon, ζ̄, ū there)

    # ---------------------------------------------------------------- control
    @property
    def sample_s(self) -> float:
        """MPC sample time δt [s]."""
        return self.mpc.config.sample_s

    @property
    def plan(self) -> NominalPlan | None:
        """The latest nominal plan (None before the first solve)."""
        return self._plan

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Replace the obstacles at run time (at most ``obstacle_slots``; no rebuild)."""
        constraints = replace(self.constraints, obstacles=tuple(obstacles))
        self.mpc.set_constraints(constraints)
        self.constraints = constraints

    def prepare_vehicle_loss(self, settings: HealthSettings | None = None,
                             fractions: tuple[float, ...] = DEFAULT_FRACTIONS) -> float:
        """Derive every single-vehicle loss case now and watch the vehicles' thrust from then on.

        Build time, not loop time: U_w (Lemma 1), tube, tightened sets, terminal levels and an
        allocator for each vehicle at each fraction of T_m (``vehicle_loss``). Each tick,
        ``feedback`` then compares the thrust every vehicle reports with the thrust it was
        commanded (``vehicle_health``); a confirmed failure switches the controller to the
        matching case (:meth:`vehicle_fault`, ``ControlDiagnostics.failed_vehicle``). Returns the
        time it took [s].
        """
        start = time.perf_counter()
        self.loss_configurations = loss_configurations(self.model, self.airframe, self.weights,
                                                       self.constraints.obstacles, self.wrench_set, fractions)
        if settings is None:
            settings = HealthSettings(time_constant_s=self.airframe.vehicle.actuator_time_constant_s,
                                      max_thrust_N=self.airframe.vehicle.max_thrust_N)
        self.health = VehicleHealthMonitor(self.model.n, settings)
        return time.perf_counter() - start

    def _watch_vehicles(self, vehicle_states: Sequence[VehicleState], t_s: float) -> None:
        """Health check of one tick; on a confirmed failure, switch sets and allocation (no rebuild)."""
        assert self.health is not None
        last = self._last_commands
        commanded = error = None
        if last is not None:
            commanded = [c.thrust_N for c in last[1]]
            # angle between each vehicle's reported and commanded thrust axis R_i e3
            cos = [float(v.rotation[:, 2] @ c.rotation_cmd[:, 2]) for v, c in zip(vehicle_states, last[1])]
            error = np.arccos(np.clip(cos, -1.0, 1.0))
        for failure in self.health.update(t_s, [v.thrust_N for v in vehicle_states], commanded, error):
            case = None if self.vehicle_fault is not None else \
                select(self.loss_configurations, failure.vehicle, failure.capacity)  # the cases cover one vehicle
            if case is None:
                self.unhandled_failures.append(failure)
                continue
            start = time.perf_counter()
            constraints = replace(case.constraints, obstacles=self.constraints.obstacles)
            self.mpc.set_constraints(constraints)
            self.constraints = constraints
            self.wrench_set, self.tube, self.tightened = case.wrench_set, case.tube, case.tightened
            self.allocator = case.allocator
            self.vehicle_fault = VehicleFault(vehicle=failure.vehicle, detected_t_s=failure.t_s,
                                              capacity=failure.capacity, thrust_fraction=case.thrust_fraction,
                                              switch_s=time.perf_counter() - start)

    def reset(self) -> None:
        """Forget the nominal: the next solve re-initialises ζ̄ = ζ."""
        with self._lock:
            self._plan = None
            self._reference = None
            self._next_sample_s = -math.inf
            self._last_commands = None
            self._tail = None
        self.mpc.reset()

    def mpc_due(self, t_s: float) -> bool:
        """True when ``t_s`` [s] has reached the next MPC sample time."""
        return t_s >= self._next_sample_s - SAMPLE_TIME_TOLERANCE_S

    def step(self, load_state: LoadState, vehicle_states: Sequence[VehicleState],
             reference: LoadReference, t_s: float) -> ControlOutput:
        """One call of Algorithm 1 at time ``t_s`` [s] (call at the feedback rate).

        Solves the MPC when ``t_s`` reaches the next sample time, then runs the
        feedback and the allocation.
        """
        if self.mpc_due(t_s):
            self.solve_mpc(load_state, reference, t_s)
        return self.feedback(load_state, vehicle_states, t_s)

    def solve_mpc(self, load_state: LoadState, reference: LoadReference, t_s: float) -> MpcSolution:
        """Solve the NMPC at t_k = ``t_s`` and publish the new plan atomically.

        The nominal initial state is ζ̄(t_k) from the current plan, or the
        measured ``load_state`` when there is none (Algorithm 1's
        initialisation, validated against the admissible set).
        """
        plan = self._plan
        if reference is not self._reference:
            # the goal must lie in the nominal (tightened) set, Remark 3
            self.mpc.check_admissible(
                nm.pack_state(reference.position_m, reference.rotation, np.zeros(3), np.zeros(3)),
                "reference")
        if plan is None:
            lim = self.airframe.limits
            self.mpc.check_admissible(load_state, "load_state",
                                      (lim.tilt_cos_min, lim.tilt_cos_max), lim.omega_max_rad_s)
            x0 = state_vector(load_state)
        else:
            x0 = self._nominal_state(plan, t_s)[0]
        x0[nm.ROT] = project_to_so3(x0[nm.ROT].reshape(3, 3)).reshape(9)
        solution = self.mpc.solve(x0, reference, t_s)
        states = self._integrate(x0, solution.inputs)
        new_plan = NominalPlan(float(t_s), states, solution.inputs, solution, reference)
        with self._lock:
            self._plan = new_plan
            self._reference = reference
            self._next_sample_s = float(t_s) + self.sample_s
        return solution

    def adopt_plan(self, plan: NominalPlan, reference: LoadReference) -> None:
        """Use a plan solved elsewhere (e.g. by ``mpc_worker.MpcWorker``) for the feedback.

        Same hand-over as :meth:`solve_mpc`'s own: atomic, and a plan older than
        the one in use is ignored (results can only arrive in order, but a
        reset may leave one in flight).
        """
        with self._lock:
            if self._plan is not None and plan.t_s < self._plan.t_s:
                return
            self._plan = plan
            self._reference = reference
            self._next_sample_s = float(plan.t_s) + self.sample_s

    def feedback(self, load_state: LoadState, vehicle_states: Sequence[VehicleState],
                 t_s: float) -> ControlOutput:
        """Ancillary feedback (32)-(34) + allocation + (45)-(46) at ``t_s`` [s].

        Raises
        ------
        RuntimeError
            If no MPC solve has happened yet.
        """
        with self._lock:
            plan = self._plan
        if plan is None:
            raise RuntimeError("feedback() before the first solve_mpc(): no nominal yet")
        if self.health is not None:
            self._watch_vehicles(vehicle_states, t_s)
        j, ds = self._segment(plan, t_s)
        if j < plan.inputs.shape[0]:  # the usual case: the flow from knot j is part of the call below
            x_from, u_bar = plan.states[j], plan.inputs[j]
        else:  # past the horizon: the terminal law's flow, then a zero-length step
            x_from, u_bar = self._nominal_state(plan, t_s)
            ds = 0.0
        x_bar, w_dot, F_0d, tau_0d = self._feedback_law(
            x_from, u_bar, ds, load_state.position_m, load_state.rotation, load_state.velocity_m_s,
            load_state.angular_velocity_rad_s)
        nominal = NominalPoint.trusted(
            position_m=x_bar[nm.POS], rotation=x_bar[nm.ROT].reshape(3, 3), velocity_m_s=x_bar[nm.VEL],
            angular_velocity_rad_s=x_bar[nm.OMEGA], force_N=u_bar[nm.FORCE].copy(),
            torque_Nm=u_bar[nm.TORQUE].copy(), angular_accel_rad_s2=w_dot)
        out = build_output(self, load_state, vehicle_states, nominal, F_0d, tau_0d, plan, t_s,
                           self._last_commands)
        self._last_commands = (float(t_s), out.commands)
        return out

    # ---------------------------------------------------------------- nominal
    def _buffered(self, function: ca.Function, codegen: bool) -> BufferedCall:
        """``function`` compiled to C (cached) when ``codegen`` and a compiler allow, else in
        CasADi's VM (same formulas, slower; the reason is kept in ``compile_errors``)."""
        if codegen and solver_cache.compiler_available():
            try:
                function, _ = solver_cache.compiled_function(function)
            except (RuntimeError, OSError, subprocess.SubprocessError) as exc:
                self.compile_errors.append(f"{function.name()}: {exc}")
        return BufferedCall(function)

    def _integrate(self, x0: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        xs = [x0]
        for u in inputs:
            xs.append(self._knot(xs[-1], u))
        return np.array(xs)

    def _segment(self, plan: NominalPlan, t_s: float) -> tuple[int, float]:
        """(knot j, time since knot j [s]) of ``t_s`` in a plan (ZOH inputs; j = N past the horizon).

        A time within ``SAMPLE_TIME_TOLERANCE_S`` after the knot counts as the knot itself.
        """
        elapsed = max(0.0, float(t_s) - plan.t_s)
        N = plan.inputs.shape[0]
        j = min(int(math.floor(elapsed / self.sample_s + SAMPLE_TIME_TOLERANCE_S)), N)
        ds = elapsed - j * self.sample_s
        return j, ds if ds > SAMPLE_TIME_TOLERANCE_S else 0.0

    def _nominal_state(self, plan: NominalPlan, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """ζ̄(t), ū(t) of a plan at time t (ZOH inputs, exact (21) flow)."""
        j, ds = self._segment(plan, t_s)
        N = plan.inputs.shape[0]
        if j >= N:  # past the horizon (MPC late): follow the terminal law, δt steps
            tail = max(0.0, float(t_s) - plan.t_s) - N * self.sample_s
            ref = plan.reference
            # Resume from the last whole δt step reached for this plan (the same steps as from
            # x̄_N): from scratch, a tick's cost grew with the outage, ~1 ms per second of it.
            done = self._tail
            if done is not None and done[0] is plan and done[1] * self.sample_s <= tail + SAMPLE_TIME_TOLERANCE_S:
                steps, x, u = done[1], done[2].copy(), done[3]
            else:
                steps, x = 0, plan.states[N].copy()
                u = self.mpc.terminal_input(x, ref.position_m, ref.rotation)
            tail -= steps * self.sample_s
            while tail > SAMPLE_TIME_TOLERANCE_S:
                h = min(tail, self.sample_s)
                x = self._flow(x, u, h)
                tail -= h
                u = self.mpc.terminal_input(x, ref.position_m, ref.rotation)
                if h == self.sample_s:
                    steps += 1
                    self._tail = (plan, steps, np.array(x, dtype=float), u)
            return x, u
        u = plan.inputs[j]
        x = self._flow(plan.states[j], u, ds) if ds > 0.0 else plan.states[j].copy()
        return x, u


def _polar_rotation_sx(M: ca.SX, iterations: int) -> ca.SX:
    """Polar factor of a near-rotation ``M`` (3, 3): Newton's X ← ½(X + X⁻ᵀ), X⁻ᵀ = cof(X)/det X."""
    X = M
    for _ in range(iterations):
        r0, r1, r2 = X[0, :].T, X[1, :].T, X[2, :].T
        cofactors = ca.horzcat(ca.cross(r1, r2), ca.cross(r2, r0), ca.cross(r0, r1)).T
        X = 0.5 * (X + cofactors / ca.dot(r0, ca.cross(r1, r2)))
    return X


def _nominal_dynamics(model: NominalModel) -> ca.Function:
    return nm.dynamics_function(model.m_t_kg, model.M_t_kg_m2, model.gravity_m_s2)


def knot_function(model: NominalModel, sample_s: float) -> ca.Function:
    """``x⁺ = P_SO(3)(RK4_δt(x, u))``: the next knot of a plan (RK4 of (21), then back on SO(3))."""
    x, u = ca.SX.sym("x", nm.STATE_DIM), ca.SX.sym("u", nm.INPUT_DIM)
    x_next = nm.rk4_step(_nominal_dynamics(model), x, u, sample_s)
    R = _polar_rotation_sx(nm.rotation_of(x_next), POLAR_ITERATIONS)
    x_next = ca.vertcat(x_next[nm.POS], ca.reshape(R.T, 9, 1), x_next[nm.VEL], x_next[nm.OMEGA])  # row-major R
    return ca.Function("mavts_nominal_knot", [x, u], [x_next], ["x", "u"], ["x_next"])


def flow_function(model: NominalModel) -> ca.Function:
    """``x(h)``: one RK4 step of (21) over ``h`` [s] (≤ δt) with ``u`` held."""
    x, u, h = ca.SX.sym("x", nm.STATE_DIM), ca.SX.sym("u", nm.INPUT_DIM), ca.SX.sym("h")
    return ca.Function("mavts_nominal_flow", [x, u, h], [nm.rk4_step(_nominal_dynamics(model), x, u, h)],
                       ["x", "u", "h"], ["x_h"])


def nominal_feedback_function(model: NominalModel, M_t_kg_m2: np.ndarray, gains: Gains) -> ca.Function:
    """One tick's numbers: ζ̄ = RK4 over h from a knot, its ω̄̇ ((21)) and the law (33)-(34).

    Inputs ``(x_knot, u, h, p0, R0 (row-major), v0, omega0)``, outputs ``(x_bar, w_dot_bar,
    F_0d, tau_0d)``; ``M_t_kg_m2`` is the law's inertia (the system model's).
    """
    f = _nominal_dynamics(model)
    x, u, h = ca.SX.sym("x", nm.STATE_DIM), ca.SX.sym("u", nm.INPUT_DIM), ca.SX.sym("h")
    p0, R0, v0, w0 = (ca.SX.sym(n, k) for n, k in (("p0", 3), ("R0", 9), ("v0", 3), ("w0", 3)))
    x_bar = nm.rk4_step(f, x, u, h)
    w_dot = f(x_bar, u)[nm.OMEGA]
    F, tau = ancillary_wrench_sx(p0, ca.reshape(R0, 3, 3).T, v0, w0, x_bar[nm.POS], nm.rotation_of(x_bar),
                                 x_bar[nm.VEL], x_bar[nm.OMEGA], u[nm.FORCE], w_dot, M_t_kg_m2, gains)
    return ca.Function("mavts_nominal_feedback", [x, u, h, p0, R0, v0, w0], [x_bar, w_dot, F, tau],
                       ["x_knot", "u", "h", "p0", "R0", "v0", "omega0"], ["x_bar", "w_dot_bar", "F_0d", "tau_0d"])

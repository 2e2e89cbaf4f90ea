"""Nominal NMPC (42) of the tube-based scheme, built once and warm-started.

``NominalMpc`` transcribes (42) once (``nmpc_problem``), builds the solver
(``nmpc_solver``: Gauss-Newton SQP with HPIPM, code generated and cached, or
IPOPT), and then at every sample ``t_k``:

1. warm-starts from the previous plan shifted by one sample, its tail
   extended by the terminal laws (47)-(48), (51)-(52) — the candidate (E.1) of
   the paper's feasibility proof; on the first call the terminal laws are
   rolled out from the initial state;
2. imposes the terminal set Ω_r × Ω_t on x̄_N once that candidate reaches it
   (before, Ω is out of reach within one horizon from the paper's initial
   state and only the terminal cost acts; see ``docs/nmpc.md``);
3. solves, times the solve, and on failure or overrun (warm solves slower
   than ``MpcConfig.budget_s``; a cold start is exempt) falls back to the
   shifted previous plan, and when none is left (first call, or N failures in
   a row) to the terminal controller; ``MpcSolution.fallback`` says which, and
   ``MpcSolution.status`` why (the solver's status, ``non_finite_solution`` for
   an answer with NaN or inf, or ``overrun``).

The goal pose, obstacles and bounds are parameters: changing them never
rebuilds or recompiles anything.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from mavts_controller.mpc import model as nm
from mavts_controller.mpc import problem as npb
from mavts_controller.mpc.solver import GaussNewtonSqp, IpoptSolver
from mavts_controller.mpc.terminal import saturate_wrench, terminal_values, terminal_wrench
from mavts_controller.mpc.types import MpcConfig, MpcConstraints, MpcSolution, MpcWeights, NominalModel
from mavts_controller.solver_cache import BufferedCall

INACTIVE_TERMINAL_LEVEL = 1e9
"""Level handed to the solver while Ω_r × Ω_t is not imposed (never binding)."""
PARKED_OBSTACLE_CENTRE_M = np.array([1e3, 1e3, -1e3])
"""Where unused obstacle slots are parked: 1.7 km away, never binding."""
PARKED_OBSTACLE_RADIUS_M = 1.0
TERMINAL_ENTRY_MARGIN = 0.999
"""Ω is imposed when the candidate's x̄_N is inside 0.999·Ω (strictly inside,
so the linearised constraint is feasible with margin)."""


def state_vector(state: object) -> np.ndarray:
    """18-vector of a LoadState-like object (or pass an 18-vector through)."""
    if hasattr(state, "position_m"):
        return nm.pack_state(state.position_m, state.rotation,  # type: ignore[attr-defined]
                             state.velocity_m_s, state.angular_velocity_rad_s)  # type: ignore[attr-defined]
    x = np.asarray(state, dtype=float)
    if x.shape != (nm.STATE_DIM,):
        raise ValueError(f"nominal state must be a LoadState or shape ({nm.STATE_DIM},), got {x.shape}")
    return x.copy()


@dataclass(frozen=True)
class TiltEntry:
    """How far a cold start lay outside the nominal tilt band, and when (D3b).

    The paper's start (e3ᵀR0e3 = 0.8442) is inside its band [0.8, 0.85] but
    outside the narrowed nominal band; imposing that band at once makes the
    first plan a 0.2 s bang-bang tilt manoeuvre (±4.6 N·m) that the lagging
    vehicles overshoot by 0.02 in e3ᵀR0e3, out of the paper's band. Shifting
    the band (both edges) so that the start lies on its edge, and sliding it
    back linearly, lets the nominal enter it at a rate the vehicles can follow:
    the far edge moves too, so the nominal cannot leave the start faster than
    the band slides (with the far edge in place it reaches it within 0.3 s, and
    a load lagging at T_a >= 0.061 s undershoots the paper's band).
    """

    t0_s: float
    below_lo: float  # lo − tilt at the start, >= 0
    above_hi: float  # tilt − hi at the start, >= 0

    @classmethod
    def start(cls, tilt_cos: float, t_s: float, constraints: MpcConstraints) -> "TiltEntry | None":
        below = max(0.0, constraints.tilt_cos_min - tilt_cos)
        above = max(0.0, tilt_cos - constraints.tilt_cos_max)
        return cls(float(t_s), below, above) if below > 0.0 or above > 0.0 else None

    def band(self, lo: float, hi: float, t_s: float, entry_s: float, edges: str = "both") -> tuple[float, float]:
        """The entry band at ``t_s``: ``edges`` ``"both"`` shifts the band, ``"near"`` widens its near edge."""
        left = 0.0 if entry_s <= 0.0 else max(0.0, 1.0 - (t_s - self.t0_s) / entry_s)
        if edges == "near":
            return lo - self.below_lo * left, hi + self.above_hi * left
        shift = (self.above_hi - self.below_lo) * left
        return lo + shift, hi + shift


class NominalMpc:
    """NMPC (42) on the nominal dynamics (21).

    Parameters
    ----------
    model : NominalModel
        m_t, M_t, g.
    constraints : MpcConstraints
        Tightened sets (43)-(44), terminal levels, obstacles.
    weights : MpcWeights
        Cost weights and terminal-law gains.
    config : MpcConfig
        Horizon, sample time, solver.

    Attributes
    ----------
    backend : GaussNewtonSqp or IpoptSolver
        The numerical back end (anything with their ``solve`` signature
        returning a ``BackendResult``; a fault harness wraps it).
    build_seconds : float
        Time spent building (and, if not cached, compiling) the solver [s].
    """

    def __init__(self, model: NominalModel, constraints: MpcConstraints, weights: MpcWeights,
                 config: MpcConfig | None = None) -> None:
        self.model = model
        self.config = config if config is not None else MpcConfig()
        self.weights = weights
        self.layout = npb.ProblemLayout(self.config.horizon_steps, self.config.obstacle_slots)
        self.constraints = constraints
        self._check_obstacle_count(constraints)
        start = time.perf_counter()
        problem = npb.build_problem(self.layout, model.m_t_kg, model.M_t_kg_m2,
                                    model.gravity_m_s2, self.config.sample_s)
        if self.config.solver == "sqp_hpipm":
            self.backend: GaussNewtonSqp | IpoptSolver = GaussNewtonSqp(
                problem, self.config.codegen, self.config.regularization,
                self.config.step_tolerance, self.config.qp_tolerance, self.config.input_damping,
                self.config.refinement_damping, self.config.refinement_qp_tolerance,
                time.thread_time if self.config.budget_clock == "cpu" else time.perf_counter)
        else:
            self.backend = IpoptSolver(problem, self.config.ipopt_tolerance,
                                       self.config.ipopt_max_iterations)
        self.build_seconds = time.perf_counter() - start
        self._step = nm.discrete_function(model.m_t_kg, model.M_t_kg_m2, model.gravity_m_s2,
                                          self.config.sample_s)
        self._step_call = BufferedCall(self._step)
        self._plan: np.ndarray | None = None
        self._failures_in_row = 0
        self._entry: TiltEntry | None = None

    # ------------------------------------------------------------------ set-up
    def _check_obstacle_count(self, constraints: MpcConstraints) -> None:
        if len(constraints.obstacles) > self.layout.n_obstacles:
            raise ValueError(f"constraints.obstacles has {len(constraints.obstacles)} entries, "
                             f"bound <= obstacle_slots = {self.layout.n_obstacles} (rebuild to add)")

    def set_constraints(self, constraints: MpcConstraints) -> None:
        """Replace bounds/obstacles at run time (no rebuild)."""
        self._check_obstacle_count(constraints)
        self.constraints = constraints

    def reset(self) -> None:
        """Forget the previous plan (next solve is a cold start)."""
        self._plan = None
        self._failures_in_row = 0
        self._entry = None

    # ----------------------------------------------------------- admissibility
    def check_admissible(self, state: object, name: str,
                         tilt_band: tuple[float, float] | None = None,
                         omega_max_rad_s: float | None = None) -> None:
        """Raise ValueError if ``state`` is outside the admissible state set.

        Checks the tilt band (default: the nominal band of ``constraints``;
        pass the untightened band for a measured state), ‖ω‖ ≤ ω_max and
        every obstacle (physical radius plus inflation, Remark 3); ``name``
        prefixes the field in the message.
        """
        c = self.constraints
        lo, hi = tilt_band if tilt_band is not None else (c.tilt_cos_min, c.tilt_cos_max)
        w_max = c.omega_max_rad_s if omega_max_rad_s is None else float(omega_max_rad_s)
        p, R, v, w = nm.unpack_state(state_vector(state))
        tilt = float(R[2, 2])
        if not (lo <= tilt <= hi):
            raise ValueError(f"{name}.rotation: tilt e3^T R0 e3 = {tilt:.4f} outside the band "
                             f"[{lo}, {hi}]")
        rate = float(np.linalg.norm(w))
        if rate > w_max:
            raise ValueError(f"{name}.angular_velocity_rad_s: |omega| = {rate:.4f} rad/s, "
                             f"bound <= {w_max}")
        for j, ob in enumerate(c.obstacles):
            dist = float(np.linalg.norm(p - ob.centre_m))
            bound = ob.radius_m + c.obstacle_inflation_m
            if dist <= bound:
                raise ValueError(f"{name}.position_m: distance {dist:.3f} m to obstacle {j} at "
                                 f"{ob.centre_m.tolist()}, bound > {bound:.3f} m "
                                 f"(radius + position tube)")

    # ---------------------------------------------------------------- helpers
    def tilt_band(self, t_s: float) -> tuple[float, float]:
        """Tilt band imposed on the nominal at sample time ``t_s`` [s] (D3b of docs/nmpc.md).

        The nominal band of the constraints, shifted after a cold start from
        outside it so that the start lies on its edge, by an amount that shrinks
        linearly to zero within ``config.tilt_entry_s``.
        """
        lo, hi = self.constraints.tilt_cos_min, self.constraints.tilt_cos_max
        if self._entry is None:
            return lo, hi
        return self._entry.band(lo, hi, t_s, self.config.tilt_entry_s, self.config.tilt_entry_edges)

    def parameters(self, p_d: np.ndarray, R_d: np.ndarray, terminal_active: bool,
                   tilt_band: tuple[float, float] | None = None) -> np.ndarray:
        """Parameter vector of the transcription for goal (p_d [m; {E}], R_d).

        ``tilt_band`` (lo, hi) replaces the constraints' nominal band (see :meth:`tilt_band`).
        """
        c, w = self.constraints, self.weights
        obstacles = []
        for j in range(self.layout.n_obstacles):
            if j < len(c.obstacles):
                ob = c.obstacles[j]
                obstacles += [*ob.centre_m, ob.radius_m + c.obstacle_inflation_m]
            else:
                obstacles += [*PARKED_OBSTACLE_CENTRE_M, PARKED_OBSTACLE_RADIUS_M]
        eps_r = c.eps_r if terminal_active else INACTIVE_TERMINAL_LEVEL
        eps_t_sq = c.eps_t ** 2 if terminal_active else INACTIVE_TERMINAL_LEVEL
        tilt_lo, tilt_hi = tilt_band if tilt_band is not None else (c.tilt_cos_min, c.tilt_cos_max)
        bounds = {"tilt_lo": tilt_lo, "tilt_hi": tilt_hi,
                  "omega_max_rad_s": c.omega_max_rad_s,
                  "F_h_center_x_N": c.force_h_centre_N[0], "F_h_center_y_N": c.force_h_centre_N[1],
                  "F_h_radius_N": c.force_h_radius_N, "tau_max_Nm": c.torque_max_Nm,
                  "eps_r": eps_r, "eps_t_sq": eps_t_sq}
        weights = {name: getattr(w, name) for name in npb.WEIGHT_NAMES}
        return np.concatenate([np.asarray(p_d, float).reshape(3), np.asarray(R_d, float).reshape(9),
                               np.asarray(obstacles, float),
                               [bounds[k] for k in npb.BOUND_NAMES],
                               [weights[k] for k in npb.WEIGHT_NAMES]])

    def _variable_bounds(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        L, c = self.layout, self.constraints
        lbw = np.full(L.n_w, -np.inf)
        ubw = np.full(L.n_w, np.inf)
        lbw[L.x_index(0)] = x0
        ubw[L.x_index(0)] = x0  # initial state fixed through the bounds
        for k in range(L.horizon_steps):
            u = L.u_index(k)
            lbw[u.start + 2] = c.force_z_min_N
            ubw[u.start + 2] = c.force_z_max_N
            lbw[u.start + nm.INPUT_DIM: u.stop] = 0.0
            if k < L.horizon_steps - 1:  # terminal slacks exist at the last stage only
                ubw[u.start + L.s_term_r] = 0.0
                ubw[u.start + L.s_term_t] = 0.0
        return lbw, ubw

    def terminal_input(self, x: np.ndarray, p_d: np.ndarray, R_d: np.ndarray) -> np.ndarray:
        """Terminal laws (47)-(48), (51)-(52) at x, saturated into Ū (44)."""
        u = terminal_wrench(x, p_d, R_d, self.weights, self.model)
        return saturate_wrench(u, self.constraints)

    def _rollout(self, x0: np.ndarray, p_d: np.ndarray, R_d: np.ndarray, steps: int,
                 u_given: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        xs = [np.asarray(x0, float)]
        us = []
        for k in range(steps):
            u = u_given[k] if u_given is not None and k < len(u_given) else \
                self.terminal_input(xs[-1], p_d, R_d)
            us.append(u)
            # CasADi's RK4 (same expression as the transcription): 5x faster than numpy here,
            # and called through its buffer (no DM conversions)
            xs.append(self._step_call(xs[-1], u))
        return np.array(xs), np.array(us)

    def _pack(self, xs: np.ndarray, us: np.ndarray, slacks: np.ndarray | None) -> np.ndarray:
        L = self.layout
        w = np.zeros(L.n_w)
        for k in range(L.horizon_steps + 1):
            w[L.x_index(k)] = xs[k]
        for k in range(L.horizon_steps):
            u = L.u_index(k)
            w[u.start:u.start + nm.INPUT_DIM] = us[k]
            if slacks is not None:
                w[u.start + nm.INPUT_DIM:u.stop] = slacks[k]
        return w

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(states (N+1, 18), inputs (N, 6), slacks (N, n_s)) of a decision vector."""
        L = self.layout
        xs = np.array([w[L.x_index(k)] for k in range(L.horizon_steps + 1)])
        u_all = np.array([w[L.u_index(k)] for k in range(L.horizon_steps)])
        return xs, u_all[:, :nm.INPUT_DIM], u_all[:, nm.INPUT_DIM:]

    def _candidate(self, x0: np.ndarray, p_d: np.ndarray, R_d: np.ndarray) -> np.ndarray | None:
        """Shifted previous plan with a terminal-law tail (E.1), or None."""
        if self._plan is None:
            return None
        _, us, slacks = self.unpack(self._plan)
        N = self.layout.horizon_steps
        us_shift = us[1:]
        xs, us_new = self._rollout(x0, p_d, R_d, N, u_given=us_shift)
        sl = np.vstack([slacks[1:], np.zeros((1, slacks.shape[1]))])
        sl[:, self.layout.s_term_r - nm.INPUT_DIM:] = 0.0
        return self._pack(xs, us_new, sl)

    # ------------------------------------------------------------------ solve
    def solve(self, nominal_state_now: object, reference: object, t_s: float) -> MpcSolution:
        """Solve (42) from the nominal state x̄(t_k) towards the reference.

        Parameters
        ----------
        nominal_state_now : LoadState or (18,) array
            x̄(t_k) (layout of ``nmpc_model``).
        reference : LoadReference (or anything with ``position_m``, ``rotation``)
            Goal p_{0,d} [m; {E}] and R_{0,d}.
        t_s : float
            Sample time t_k [s] (recorded only).

        Returns
        -------
        MpcSolution
            Never raises on a solver failure: the fallback is reported.
        """
        x0 = state_vector(nominal_state_now)
        p_d = np.asarray(reference.position_m, float).reshape(3)  # type: ignore[attr-defined]
        R_d = np.asarray(reference.rotation, float).reshape(3, 3)  # type: ignore[attr-defined]
        N = self.layout.horizon_steps
        candidate = self._candidate(x0, p_d, R_d)
        cold = candidate is None
        if cold:
            self._entry = TiltEntry.start(float(nm.rotation_of(x0)[2, 2]), t_s, self.constraints)
            xs, us = self._rollout(x0, p_d, R_d, N)
            guess = self._pack(xs, us, None)
        else:
            guess = candidate
        xs_guess, _, _ = self.unpack(guess)
        V_r, V_t = terminal_values(xs_guess[-1], p_d, R_d, self.weights)
        active = bool(V_r <= TERMINAL_ENTRY_MARGIN * self.constraints.eps_r
                      and V_t <= TERMINAL_ENTRY_MARGIN * self.constraints.eps_t ** 2)
        p = self.parameters(p_d, R_d, active, self.tilt_band(t_s))
        lbw, ubw = self._variable_bounds(x0)
        iterations = self.config.first_solve_iterations if cold else self.config.sqp_iterations
        # a warm solve stops iterating before the budget (fewer iterations, status "iteration_budget");
        # the cold start is exempt, as from the overrun check below
        budget = math.inf if cold else self.config.budget_s
        start, start_cpu = time.perf_counter(), time.thread_time()
        result = self.backend.solve(guess, p, lbw, ubw, iterations, budget)
        solve_time = time.perf_counter() - start
        # CPU time of this thread: what the solve costs without other processes' load
        solve_cpu = time.thread_time() - start_cpu
        # a cold start (initialisation, Algorithm 1) is exempt: its answer beats
        # a terminal-law fallback, and a threaded node's feedback is not blocked
        elapsed = solve_cpu if self.config.budget_clock == "cpu" else solve_time
        overrun = (not cold) and elapsed > self.config.budget_s
        finite = bool(np.all(np.isfinite(result.w)))
        if result.success and not overrun and finite:
            self._plan = np.array(result.w, dtype=float)
            # x_0 is fixed by its bounds; remove the QP's 1e-11 round-off
            self._plan[self.layout.x_index(0)] = x0
            self._failures_in_row = 0
            fallback, status, success = "none", result.status, True
        else:
            # a solver that reports success with NaN in its answer is named as such, not by its status
            reason = (result.status if not result.success else "non_finite_solution" if not finite
                      else "overrun")
            self._failures_in_row += 1
            if candidate is not None and self._failures_in_row < N:
                self._plan = candidate
                fallback = "shifted_previous"
            else:
                xs, us = self._rollout(x0, p_d, R_d, N)
                self._plan = self._pack(xs, us, None)
                fallback = "terminal_controller"
            status, success = reason, False
        xs, us, slacks = self.unpack(self._plan)
        us = np.array([saturate_wrench(u, self.constraints) for u in us])
        return MpcSolution(t_s=float(t_s), status=status, success=success,
                           iterations=result.iterations, solve_time_s=solve_time,
                           states=xs, inputs=us, slacks=slacks, fallback=fallback,
                           terminal_constraint_active=active, cost=result.cost,
                           extra={"failures_in_row": self._failures_in_row, "cold_start": cold,
                                  "solve_cpu_time_s": solve_cpu, "converged": bool(result.converged),
                                  "step_norm": float(result.step_norm),
                                  "step_tolerance": float(self.config.step_tolerance)})

    def with_config(self, **changes: object) -> "NominalMpc":
        """A new controller with some config fields changed (rebuilds)."""
        return NominalMpc(self.model, self.constraints, self.weights,
                          replace(self.config, **changes))

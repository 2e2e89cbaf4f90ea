"""Numerical back ends for the NMPC program of ``nmpc_problem``.

``GaussNewtonSqp`` (default, ``solver="sqp_hpipm"``)
    Sequential quadratic programming with the Gauss-Newton Hessian
    ``JᵀJ`` of the sum-of-squares cost (always positive semi-definite, so the
    QP is convex even though the constraints are not), full steps, and HPIPM
    (Riccati-based interior point for OCP-structured QPs) for each QP. With a
    shifted warm start one iteration per sample is the real-time iteration
    scheme; ``max_iterations`` allows more. The QP data (H, g, A, h) come from
    one CasADi Function, compiled to C and cached by ``solver_cache`` (or run
    in CasADi's virtual machine when no compiler exists).
``IpoptSolver`` (``solver="ipopt"``)
    The same NLP through IPOPT with exact Hessian, no code generation: the
    most robust NLP solver and the reference to check the SQP's answer, but
    ~100 ms per solve here (not real time). Without a C compiler the SQP
    itself runs uncompiled in CasADi's virtual machine (~1.5x slower): that
    is the real-time choice for such a machine.

Both return a ``BackendResult``; neither raises on a failed solve.
"""

from __future__ import annotations

import math
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from mavts_controller import solver_cache
from mavts_controller.mpc.problem import SymbolicProblem
from mavts_controller.solver_cache import BufferedCall

HPIPM_INFINITY = 1e8
"""HPIPM replaces ±inf bounds by this (its documented default)."""
IPOPT_MU_INIT = 1e-3
"""IPOPT's initial barrier parameter: small, since it is warm-started."""
HPIPM_MAX_ITERATIONS = 50
"""Interior-point iterations per QP; 10-15 suffice on this problem."""


@dataclass(frozen=True)
class BackendResult:
    """Outcome of one NLP solve.

    Attributes
    ----------
    w : numpy.ndarray
        Decision vector after the solve (best iterate on failure).
    success : bool
        True when every QP (or IPOPT) reported success and no NaN appeared.
    status : str
        Solver status text (``"converged"``, ``"max_iterations"``, HPIPM or
        IPOPT return status, or an error message).
    iterations : int
        SQP iterations (QPs solved) or IPOPT iterations.
    cost : float
        Cost ``½‖r‖² + cᵀw`` at the returned iterate's linearisation point.
    step_norm : float
        ‖Δw‖∞ of the last SQP step (NaN for IPOPT): the convergence measure.
    converged : bool
        The SQP's last step was below its step tolerance, or IPOPT met its
        own tolerance.
    """

    w: np.ndarray
    success: bool
    status: str
    iterations: int
    cost: float
    step_norm: float = float("nan")
    converged: bool = False


class GaussNewtonSqp:
    """Gauss-Newton SQP with HPIPM (see module docstring).

    Parameters
    ----------
    problem : SymbolicProblem
        The transcribed NLP.
    codegen : bool
        Compile the QP-data function to C (cached on disk).
    regularization : float
        Added to the diagonal of ``JᵀJ`` so HPIPM's Riccati recursion sees a
        strictly positive definite Hessian (states with zero curvature).
    step_tolerance : float
        Converged when ``‖Δw‖∞`` falls below this (the SQP then stops).
    input_damping : float
        Proximal (Levenberg-Marquardt) weight on the wrench steps ΔF̄, Δτ̄
        [1/N², 1/(N·m)²] of the first SQP iteration of a solve. The paper-style
        input weights r1, r2 give the QP almost no curvature in the wrench,
        while the bilinear R̄F̄ term of (21) that Gauss-Newton drops is large:
        undamped full steps from a shifted plan then cycle between vertices of
        the input polytope (measured). The damping changes the steps, not the
        solution (it vanishes as Δw → 0), but it slows the SQP to a crawl
        (steps of ~0.3 N per iteration after 12 iterations, measured).
    qp_tolerance : float
        HPIPM's residual tolerances (stationarity, equality, inequality,
        complementarity) in the first iteration. Its defaults (1e-8) are not
        reached in double precision on this problem's scaling (forces ~100 N,
        slack weights ~1e3), so HPIPM would stop at its iteration limit.
    refinement_damping, refinement_qp_tolerance : float or None
        Input damping and HPIPM tolerance of the iterations after the first
        (None: the first iteration's). A converged solve needs both small:
        with damping the steps stay at ~0.1-0.4, and with HPIPM at 1e-4 the
        QP's own error (up to ~0.4 in the wrench) keeps the steps from
        shrinking below ~0.1 (measured; docs/nmpc.md D6).
    clock : callable
        Clock of the time budget (``time.perf_counter`` or ``time.thread_time``).
    """

    def __init__(self, problem: SymbolicProblem, codegen: bool, regularization: float,
                 step_tolerance: float, qp_tolerance: float,
                 input_damping: float = 0.0, refinement_damping: float | None = None,
                 refinement_qp_tolerance: float | None = None,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        w, p = problem.w, problem.p
        r = problem.residual
        J = ca.jacobian(r, w)
        L = problem.layout
        wrench = np.zeros(w.numel(), dtype=bool)
        for k in range(L.horizon_steps):
            u = L.u_index(k)
            wrench[u.start:u.start + 6] = True
        diagonal = ca.SX.sym("hessian_diagonal", w.numel())
        H = ca.triu(J.T @ J) + ca.diag(diagonal)
        H = H + ca.triu(H, False).T
        g = J.T @ r + problem.linear_cost
        A = ca.jacobian(problem.constraints, w)
        cost = 0.5 * ca.sumsqr(r) + ca.dot(problem.linear_cost, w)
        # the diagonal added to JᵀJ is an input, so the first (damped) and the later iterations share one
        # compiled Function
        fun = ca.Function("mavts_nmpc_qp", [w, p, diagonal], [H, g, A, problem.constraints, cost],
                          ["w", "p", "hessian_diagonal"], ["H", "g", "A", "h", "cost"])
        self.compiled = False
        self.was_cached = False
        self.compile_error = ""
        start = time.perf_counter()
        if codegen and solver_cache.compiler_available():
            try:
                fun, self.was_cached = solver_cache.compiled_function(fun)
                self.compiled = True
            except (RuntimeError, OSError, subprocess.SubprocessError) as exc:
                # same function in CasADi's virtual machine: slower, same answers
                self.compile_error = str(exc)
        elif codegen:
            self.compile_error = f"compiler {solver_cache.COMPILER!r} not found"
        self.build_seconds = time.perf_counter() - start
        self._fun = fun
        self._lbg = problem.constraint_lb
        self._ubg = problem.constraint_ub
        later_damping = input_damping if refinement_damping is None else refinement_damping
        self._diagonals = [np.where(wrench, regularization + d, regularization)
                           for d in (input_damping, later_damping)]
        self._tol = step_tolerance
        self._clock = clock
        # Buffers instead of DM arguments: converting the ~2000 bounds and the sparse H, A
        # to and from DMs cost ~0.3 ms per QP. The QP reads H, g, A where the QP-data
        # Function writes them; the unset warm-start inputs stay at their default, zero;
        # a fresh QP workspace per solve, as with DM calls (same answers).
        self._data = BufferedCall(self._fun)
        # [first iteration, later iterations]: one QP Function unless the refinement tolerance differs
        later_tolerance = qp_tolerance if refinement_qp_tolerance is None else refinement_qp_tolerance
        first = self._qp_call_for(H.sparsity(), A.sparsity(), qp_tolerance)
        later = first if later_tolerance == qp_tolerance else \
            self._qp_call_for(H.sparsity(), A.sparsity(), later_tolerance)
        self._qp_calls = [first, later]

    def _qp_call_for(self, h_sparsity: ca.Sparsity, a_sparsity: ca.Sparsity, tolerance: float) -> BufferedCall:
        qp = ca.conic("mavts_nmpc_hpipm", "hpipm", {"h": h_sparsity, "a": a_sparsity},
                      {"error_on_fail": False, "inf": HPIPM_INFINITY,
                       "hpipm": {"mode": "speed_abs", "iter_max": HPIPM_MAX_ITERATIONS,
                                 "res_g_max": tolerance, "res_b_max": tolerance,
                                 "res_d_max": tolerance, "res_m_max": tolerance}})
        call = BufferedCall(qp, fresh_workspace=True)
        for data_index, name in enumerate(("h", "g", "a")):  # H, g, A: the data Function's first outputs
            qp_index = ca.conic_in().index(name)
            if self._fun.sparsity_out(data_index) != qp.sparsity_in(qp_index):
                raise RuntimeError(f"QP input {name!r}: the data Function's sparsity differs from the solver's")
            call.share_input(qp_index, self._data.outputs[data_index])
        return call

    def solve(self, w0: np.ndarray, p: np.ndarray, lbw: np.ndarray, ubw: np.ndarray,
              max_iterations: int, budget_s: float = math.inf) -> BackendResult:
        """Run up to ``max_iterations`` full Gauss-Newton steps from ``w0``.

        Stops early when converged (``‖Δw‖∞ ≤ step_tolerance``, status
        ``"converged"``) or when the next iteration would end after
        ``budget_s`` (on this solver's clock, predicted from the slowest
        iteration so far; status ``"iteration_budget"``). The first iteration
        always runs: whether it fits is the caller's overrun check. One thread
        at a time: the QP data and bounds live in this solver's buffers.
        """
        start = self._clock()
        w = np.array(w0, dtype=float)
        cost = float("nan")
        status = "max_iterations"
        iterations = 0
        step = float("nan")
        slowest = 0.0
        w_in, p_in, diagonal_in = self._data.inputs
        p = np.ravel(p)
        if p.size != p_in.size:  # no silent broadcasting into the buffer
            raise ValueError(f"p has {p.size} entries, the QP-data Function takes {p_in.size}")
        p_in[:] = p
        _, _, _, h, cost_out = self._data.outputs
        for _ in range(max_iterations):
            begun = self._clock()
            if iterations > 0 and begun - start + slowest > budget_s:
                status = "iteration_budget"
                break
            later = min(iterations, 1)
            qp_call = self._qp_calls[later]
            diagonal_in[:] = self._diagonals[later]
            w_in[:] = w
            self._data.evaluate()
            cost = float(cost_out[0])
            lba, uba, lbx, ubx = (qp_call.inputs[ca.conic_in().index(name)]
                                  for name in ("lba", "uba", "lbx", "ubx"))
            np.subtract(self._lbg, h, out=lba)
            np.subtract(self._ubg, h, out=uba)
            np.subtract(lbw, w, out=lbx)
            np.subtract(ubw, w, out=ubx)
            qp_call.evaluate()
            iterations += 1
            stats = qp_call.stats()
            dw = qp_call.outputs[0].copy()
            if not stats.get("success", False) or not np.all(np.isfinite(dw)):
                return BackendResult(w, False, f"qp_failed:{stats.get('return_status')}",
                                     iterations, cost, step)
            w = w + dw
            step = float(np.max(np.abs(dw)))
            slowest = max(slowest, self._clock() - begun)
            if step < self._tol:
                status = "converged"
                break
        return BackendResult(w, True, status, iterations, cost, step, status == "converged")


class IpoptSolver:
    """The NLP through IPOPT (exact Hessian), without code generation."""

    def __init__(self, problem: SymbolicProblem, tolerance: float, max_iterations: int) -> None:
        f = 0.5 * ca.sumsqr(problem.residual) + ca.dot(problem.linear_cost, problem.w)
        nlp = {"x": problem.w, "p": problem.p, "f": f, "g": problem.constraints}
        opts = {"print_time": False, "error_on_fail": False,
                "ipopt": {"print_level": 0, "sb": "yes", "tol": tolerance,
                          "max_iter": max_iterations, "warm_start_init_point": "yes",
                          "mu_init": IPOPT_MU_INIT}}
        self._solver = ca.nlpsol("mavts_nmpc_ipopt", "ipopt", nlp, opts)
        self._lbg = problem.constraint_lb
        self._ubg = problem.constraint_ub
        self._lam_g: np.ndarray | None = None
        self._lam_x: np.ndarray | None = None
        self.compiled = False
        self.was_cached = False
        self.compile_error = ""
        self.build_seconds = 0.0

    def solve(self, w0: np.ndarray, p: np.ndarray, lbw: np.ndarray, ubw: np.ndarray,
              max_iterations: int, budget_s: float = math.inf) -> BackendResult:
        """One IPOPT solve warm-started from ``w0`` (``max_iterations`` and ``budget_s`` unused)."""
        del max_iterations, budget_s  # IPOPT's own limit is fixed at construction
        kwargs = {"x0": w0, "p": p, "lbx": lbw, "ubx": ubw, "lbg": self._lbg, "ubg": self._ubg}
        if self._lam_g is not None:
            kwargs.update(lam_g0=self._lam_g, lam_x0=self._lam_x)
        sol = self._solver(**kwargs)
        stats = self._solver.stats()
        w = np.ravel(sol["x"].full())
        ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(w)))
        if ok:
            self._lam_g = np.ravel(sol["lam_g"].full())
            self._lam_x = np.ravel(sol["lam_x"].full())
        return BackendResult(w, ok, str(stats.get("return_status")),
                             int(stats.get("iter_count", 0)), float(sol["f"]), converged=ok)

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

import subprocess
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from mavts_controller import solver_cache
from mavts_controller.nmpc_problem import SymbolicProblem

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
    """

    w: np.ndarray
    success: bool
    status: str
    iterations: int
    cost: float


class BufferedCall:
    """Calls a CasADi Function through its FunctionBuffer on fixed numpy arrays (dense inputs and outputs).

    ``function(x, ...)`` from Python converts every argument to a DM and each result
    back, which costs more than the compiled code itself for small Functions called
    every tick (the plant's control period: ~90 us of conversions on ~30 us of work);
    the buffer evaluates on the arrays' memory in place and gives the same numbers.
    """

    def __init__(self, function: ca.Function) -> None:
        self.inputs = [np.zeros(function.nnz_in(i)) for i in range(function.n_in())]
        self.outputs = [np.zeros(function.nnz_out(i)) for i in range(function.n_out())]
        self._buffer, self._evaluate = function.buffer()
        for i, arr in enumerate(self.inputs):
            self._buffer.set_arg(i, memoryview(arr))
        for i, arr in enumerate(self.outputs):
            self._buffer.set_res(i, memoryview(arr))

    def __call__(self, *args: np.ndarray) -> "np.ndarray | tuple[np.ndarray, ...]":
        """The output for ``args`` (flat nonzeros), as a new array; a tuple of them for several outputs."""
        if len(args) != len(self.inputs):
            raise ValueError(f"{len(args)} arguments, the Function takes {len(self.inputs)}")
        for i, (arr, value) in enumerate(zip(self.inputs, args)):
            flat = np.ravel(value)
            if flat.size != arr.size:  # no silent broadcasting: CasADi rejected this too
                raise ValueError(f"argument {i} has {flat.size} entries, expected {arr.size}")
            arr[:] = flat
        self._evaluate()
        if len(self.outputs) == 1:
            return self.outputs[0].copy()
        return tuple(out.copy() for out in self.outputs)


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
        Stop when ``‖Δw‖∞`` falls below this.
    input_damping : float
        Proximal (Levenberg-Marquardt) weight on the wrench steps ΔF̄, Δτ̄
        [1/N², 1/(N·m)²]. The paper-style input weights r1, r2 give the QP
        almost no curvature in the wrench, while the bilinear R̄F̄ term of (21)
        that Gauss-Newton drops is large: undamped full steps then cycle
        between vertices of the input polytope (measured). The damping
        changes the steps, not the solution (it vanishes as Δw → 0).
    qp_tolerance : float
        HPIPM's residual tolerances (stationarity, equality, inequality,
        complementarity). Its defaults (1e-8) are not reached in double
        precision on this problem's scaling (forces ~100 N, slack weights
        ~1e3), so HPIPM would stop at its iteration limit.
    """

    def __init__(self, problem: SymbolicProblem, codegen: bool, regularization: float,
                 step_tolerance: float, qp_tolerance: float,
                 input_damping: float = 0.0) -> None:
        w, p = problem.w, problem.p
        r = problem.residual
        J = ca.jacobian(r, w)
        diag = np.full(w.numel(), regularization)
        L = problem.layout
        for k in range(L.horizon_steps):
            u = L.u_index(k)
            diag[u.start:u.start + 6] += input_damping
        H = ca.triu(J.T @ J) + ca.diag(ca.DM(diag))
        H = H + ca.triu(H, False).T
        g = J.T @ r + problem.linear_cost
        A = ca.jacobian(problem.constraints, w)
        cost = 0.5 * ca.sumsqr(r) + ca.dot(problem.linear_cost, w)
        fun = ca.Function("mavts_nmpc_qp", [w, p], [H, g, A, problem.constraints, cost],
                          ["w", "p"], ["H", "g", "A", "h", "cost"])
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
        self._qp = ca.conic("mavts_nmpc_hpipm", "hpipm",
                            {"h": H.sparsity(), "a": A.sparsity()},
                            {"error_on_fail": False, "inf": HPIPM_INFINITY,
                             "hpipm": {"mode": "speed_abs", "iter_max": HPIPM_MAX_ITERATIONS,
                                       "res_g_max": qp_tolerance, "res_b_max": qp_tolerance,
                                       "res_d_max": qp_tolerance, "res_m_max": qp_tolerance}})
        self._tol = step_tolerance

    def solve(self, w0: np.ndarray, p: np.ndarray, lbw: np.ndarray, ubw: np.ndarray,
              max_iterations: int) -> BackendResult:
        """Run up to ``max_iterations`` full Gauss-Newton steps from ``w0``."""
        w = np.array(w0, dtype=float)
        cost = float("nan")
        status = "max_iterations"
        iterations = 0
        for _ in range(max_iterations):
            H, g, A, h, cost_dm = self._fun(w, p)
            cost = float(cost_dm)
            sol = self._qp(h=H, g=g, a=A, lba=self._lbg - np.ravel(h.full()),
                           uba=self._ubg - np.ravel(h.full()), lbx=lbw - w, ubx=ubw - w)
            iterations += 1
            stats = self._qp.stats()
            dw = np.ravel(sol["x"].full())
            if not stats.get("success", False) or not np.all(np.isfinite(dw)):
                return BackendResult(w, False, f"qp_failed:{stats.get('return_status')}",
                                     iterations, cost)
            w = w + dw
            if np.max(np.abs(dw)) < self._tol:
                status = "converged"
                break
        return BackendResult(w, True, status, iterations, cost)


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
              max_iterations: int) -> BackendResult:
        """One IPOPT solve warm-started from ``w0`` (``max_iterations`` unused)."""
        del max_iterations  # IPOPT's own limit is fixed at construction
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
                             int(stats.get("iter_count", 0)), float(sol["f"]))

"""Allocation of the commanded wrench to thrust vectors in U_T, and (45)-(46).

The paper omits the allocation (Remark 2). Ours solves, every tick,

    min_Y  1/2 sum_i |Y_i|^2   s.t.  B Y = u_0d,  Y_i in U_T                 (P)

``U_T = {Y : |Y| <= T_m, angle(Y, -e3) <= acos L_c}`` (cone ∩ ball, {F_l}).

Method
------
1. Fast path: the minimum-norm solution ``Y = B^+ u`` (precomputed pseudo-
   inverse). If every ``Y_i`` is in U_T it solves (P) exactly.
2. Otherwise the dual of (P): ``Y(lam) = P_UT(B_i^T lam)`` blockwise and
   ``theta(lam) = sum_i psi(B_i^T lam) - lam^T u`` (convex, ``grad = B Y(lam) - u``),
   minimised by a semismooth Newton method with the exact generalized Jacobian
   of the projection and Armijo backtracking, warm-started from the last tick.
   Converges to the exact solution whenever u is reachable (in particular
   whenever ``u in U_w``); the output is always a projection, so always in U_T.
3. If Newton does not reach ``|B Y - u| <= tol`` within ``NEWTON_MAX_ITER``
   (u not reachable), u is projected onto U_w (closed form; allocatable by
   Lemma 1 / ``wrench_set``) and that wrench is allocated exactly, as the paper
   projects its commanded wrench onto S5 x S7; ``feasible=False``, method
   ``projected_Uw`` and the residual ``B Y - u`` are reported. (A bounded
   regularised-dual "closest" fallback exists for the case that fails too.)

Then (45)-(46): ``T_i = |Y_i|``, ``R_bar_i e3 = -R0 Y_i / T_i`` (PAPER-NOTES 4:
``Y_i = -T_i R0^T R_i e3``), yaw from ``psi``; the commanded body rate is the
finite difference of successive commands.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mavts_controller.airframe import Airframe, SystemModel
from mavts_controller.so3 import log_so3
from mavts_controller.state import VehicleCommand

if TYPE_CHECKING:  # pragma: no cover
    from mavts_controller.wrench_set import WrenchSet

FloatArray = NDArray[np.float64]

RESIDUAL_TOL = 1e-7  # |B Y - u| accepted as exact [N, N m]
MEMBERSHIP_TOL = 1e-9  # slack of the U_T check of the fast path [N]
NEWTON_MAX_ITER = 15  # reachable wrenches converge in <= 10 (dense test); more means unreachable
OUTSIDE_UW_MAX_ITER = 6  # a wrench outside U_w may still be reachable: a short try
PROJECTED_MAX_ITER = 30  # Newton on the wrench projected onto U_w (reachable by construction)
CLOSEST_MAX_ITER = 10  # last resort, time-bounded
NEWTON_DAMPING = 1e-10  # added to the Newton matrix (all-apex vehicles make it singular)
ARMIJO_C = 1e-4
ARMIJO_MAX_HALVINGS = 30
GRADIENT_DROP = 0.5  # accepted decrease of |grad| when theta's decrease is below rounding
REGULARISED_RHO = 1e4  # weight of the wrench error in the infeasible fallback
TORQUE_WEIGHT_M = 0.5  # regulariser weight w of the torque rows: 1 N m of torque error counts like w^2 = 0.25 N of force error
MIN_THRUST_FOR_DIRECTION_N = 1e-6  # at or below: keep the vehicle at its home attitude


@dataclass(frozen=True)
class AllocationResult:
    """Thrust vectors for one commanded wrench.

    Attributes
    ----------
    thrust_vectors_N : (n, 3) Y_i [N; {F_l}], always in U_T.
    feasible : the commanded wrench is reproduced within ``RESIDUAL_TOL``.
    residual : (6,) ``B Y - u_0d`` [N, N m].
    method : "min_norm", "newton", "projected_Uw" or "closest" (the last two: infeasible).
    iterations : Newton iterations used.
    achieved_wrench : (6,) ``B Y`` [N, N m; {F_c}].
    """

    thrust_vectors_N: FloatArray
    feasible: bool
    residual: FloatArray
    method: str
    iterations: int
    achieved_wrench: FloatArray


class Allocator:
    """Pre-computed allocation for one system model (warm-started between calls)."""

    def __init__(self, model: SystemModel, airframe: Airframe, wrench_set: "WrenchSet | None" = None,
                 thrust_limits_N: ArrayLike | None = None) -> None:
        """``thrust_limits_N`` (n,) gives each vehicle its own T_m [N] (a failed vehicle 0, which
        then gets no thrust and no share of the minimum-norm solution); None: T_m for all.
        ``wrench_set`` must then be the U_w of those limits (``wrench_set.admissible_wrench_set``)."""
        self._model, self._airframe = model, airframe
        self.wrench_set = wrench_set  # U_w for the fallback; computed on first need if None
        self.n = model.n
        self.B = np.array(model.B)
        self.Bt3 = self.B.T.reshape(self.n, 3, 6)  # B_i^T blocks
        if thrust_limits_N is None:
            self.T_m = np.full(self.n, airframe.vehicle.max_thrust_N)
            B_active = self.B
        else:
            from mavts_controller.wrench_set import vehicle_thrust_limits  # the one check of the limits

            self.T_m = np.array(vehicle_thrust_limits(airframe, thrust_limits_N))
            # the minimum-norm solution and the dual's start use only vehicles that can thrust
            B_active = self.B * np.repeat(self.T_m > 0.0, 3)[None, :]
        self.thrust_limits_N = self.T_m.copy()
        self.B_pinv = np.linalg.pinv(B_active)
        self.T_m_sq_N2 = self.T_m**2
        cos_a = airframe.joint_cos_min
        self.tan_a = math.sqrt(1.0 - cos_a * cos_a) / cos_a
        w = np.ones(6)
        w[3:] = TORQUE_WEIGHT_M
        self.inv_weight_sq = 1.0 / (w * w)  # regulariser metric for lam
        self.lam = np.zeros(6)
        self.eye6 = np.eye(6)
        self.BBt_inv = np.linalg.inv(B_active @ B_active.T)

    def _gradient_norm(self, u: FloatArray, lam: FloatArray) -> float:
        P, _ = self._project(self.Bt3 @ lam, False)
        return float(np.linalg.norm(self.B @ P.ravel() - u))

    # -- projection onto U_T (cone around -e3 ∩ ball), vectorised over vehicles --
    def _project(self, D: FloatArray, want_jacobian: bool) -> tuple[FloatArray, FloatArray | None]:
        t = self.tan_a
        s = -D[:, 2]  # axial component along -e3
        r = np.hypot(D[:, 0], D[:, 1])
        inside = r <= t * s
        polar = t * r <= -s
        P = D.copy()
        J = np.broadcast_to(np.eye(3), (self.n, 3, 3)).copy() if want_jacobian else None
        side = ~(inside | polar)
        if np.any(side):
            idx = np.nonzero(side)[0]
            rs, ss = r[idx], s[idx]
            c = (ss + t * rs) / (1.0 + t * t)
            hh = np.zeros((idx.size, 3))
            hh[:, 0] = D[idx, 0] / rs
            hh[:, 1] = D[idx, 1] / rs
            g = hh * t
            g[:, 2] -= 1.0  # a + t h_hat with a = -e3
            P[idx] = c[:, None] * g
            if want_jacobian:
                lat = np.zeros((idx.size, 3, 3))
                lat[:, 0, 0] = lat[:, 1, 1] = 1.0
                lat -= hh[:, :, None] * hh[:, None, :]
                J[idx] = g[:, :, None] * g[:, None, :] / (1.0 + t * t) + (c * t / rs)[:, None, None] * lat
        if np.any(polar):
            P[polar] = 0.0
            if want_jacobian:
                J[polar] = 0.0
        norm = np.sqrt(np.einsum("ij,ij->i", P, P))
        big = norm > self.T_m
        if np.any(big):
            idx = np.nonzero(big)[0]
            ph = P[idx] / norm[idx, None]
            T_m = self.T_m[idx]
            if want_jacobian:
                JB = (T_m / norm[idx])[:, None, None] * (np.eye(3) - ph[:, :, None] * ph[:, None, :])
                Jc = JB @ J[idx]
                J[idx] = 0.5 * (Jc + np.transpose(Jc, (0, 2, 1)))
            P[idx] = T_m[:, None] * ph
        return P, J

    def _psi_sum(self, D: FloatArray, P: FloatArray) -> float:
        return float(np.einsum("ij,ij->", D, P) - 0.5 * np.einsum("ij,ij->", P, P))

    def _newton(
        self, u: FloatArray, lam: FloatArray, reg: float, max_iter: int = NEWTON_MAX_ITER
    ) -> tuple[FloatArray, FloatArray, int, bool]:
        """Minimise ``theta(lam) + reg/2 |lam|_W^2``.

        Returns ``(lam, Y, iterations, converged)``; for ``reg == 0`` converged
        means ``|B Y - u| <= RESIDUAL_TOL``, else a stationary point was reached.
        """
        reg_diag = reg * self.inv_weight_sq
        D = self.Bt3 @ lam
        P, J = self._project(D, True)
        val = self._psi_sum(D, P) - lam @ u + 0.5 * lam @ (reg_diag * lam)
        it = 0
        while True:
            grad = self.B @ P.ravel() - u + reg_diag * lam
            if np.linalg.norm(grad) <= RESIDUAL_TOL:
                return lam, P, it, True
            if it == max_iter:
                return lam, P, it, False
            it += 1
            H = np.einsum("kia,kij,kjb->ab", self.Bt3, J, self.Bt3)
            H[np.diag_indices(6)] += reg_diag + NEWTON_DAMPING
            step = -np.linalg.solve(H, grad)
            slope = float(grad @ step)
            alpha = 1.0
            gnorm = float(np.linalg.norm(grad))
            for _ in range(ARMIJO_MAX_HALVINGS):
                lam_new = lam + alpha * step
                D = self.Bt3 @ lam_new
                P, J = self._project(D, True)
                val_new = self._psi_sum(D, P) - lam_new @ u + 0.5 * lam_new @ (reg_diag * lam_new)
                # Armijo on theta, or (near the solution, where theta's rounding
                # error hides the decrease) a sufficient drop of the gradient norm.
                if val_new <= val + ARMIJO_C * alpha * slope:
                    break
                g_new = self.B @ P.ravel() - u + reg_diag * lam_new
                if np.linalg.norm(g_new) <= GRADIENT_DROP * gnorm:
                    break
                alpha *= 0.5
            lam, val = lam_new, val_new

    def allocate(self, F_0d_N: ArrayLike, tau_0d_Nm: ArrayLike) -> AllocationResult:
        """Thrust vectors for the wrench ``(F_0d [N; {F_c}], tau_0d [N m; {F_c}])``."""
        F, tau = np.asarray(F_0d_N, dtype=float), np.asarray(tau_0d_Nm, dtype=float)
        u = np.concatenate([F.ravel(), tau.ravel()])
        # each part a 3-vector (a 4 + 2 split also has 6 entries); the method: np.all's dispatch costs more
        if F.shape != (3,) or tau.shape != (3,) or not np.isfinite(u).all():
            raise ValueError(f"wrench (F_0d_N, tau_0d_Nm) must be two finite 3-vectors, got {u.tolist()}")
        Y = (self.B_pinv @ u).reshape(self.n, 3)
        if self._in_U_T(Y):
            achieved = self.B @ Y.ravel()
            return AllocationResult(Y, True, achieved - u, "min_norm", 0, achieved)
        # Warm start from the last tick unless the pseudo-inverse multiplier is closer.
        lam0 = self.BBt_inv @ u
        if self._gradient_norm(u, self.lam) < self._gradient_norm(u, lam0):
            lam0 = self.lam
        # Inside U_w Newton must succeed; outside it is only tried briefly before
        # falling back to the projection (keeps the worst-case tick short).
        cap = NEWTON_MAX_ITER if self._in_Uw(u) else OUTSIDE_UW_MAX_ITER
        lam, P, iters, ok = self._newton(u, lam0, 0.0, cap)
        method = "newton"
        if not ok:
            # Unreachable (or nearly): do what the paper does, project u onto U_w
            # (allocatable by construction) and allocate that exactly.
            u_w = self._project_onto_Uw(u)
            lam_w, P_w, more, ok_w = self._newton(u_w, self.BBt_inv @ u_w, 0.0, PROJECTED_MAX_ITER)
            iters += more
            if ok_w:
                lam, P, method = lam_w, P_w, "projected_Uw"
            else:  # should not happen; bounded-time closest-wrench fallback
                lam, P, more, _ = self._newton(u, lam, 1.0 / REGULARISED_RHO, CLOSEST_MAX_ITER)
                iters += more
                method = "closest"
        self.lam = lam if ok or method == "projected_Uw" else np.zeros(6)
        achieved = self.B @ P.ravel()
        residual = achieved - u
        return AllocationResult(P, bool(ok), residual, method, iters, achieved)

    def _in_U_T(self, Y: FloatArray) -> bool:
        """Every Y_i in U_T, within ``MEMBERSHIP_TOL`` on the cone (the fast path's test)."""
        s = -Y[:, 2]  # axial component along -e3
        r = np.hypot(Y[:, 0], Y[:, 1])
        # array methods and max() instead of np.all(): same comparisons, less dispatch
        return bool((r <= self.tan_a * s + MEMBERSHIP_TOL).all()) and \
            bool((np.einsum("ij,ij->i", Y, Y) <= self.T_m_sq_N2).all())

    def _in_Uw(self, u: FloatArray) -> bool:
        return bool(np.allclose(self._project_onto_Uw(u), u, rtol=0.0, atol=1e-12))

    def _project_onto_Uw(self, u: FloatArray) -> FloatArray:
        """Euclidean projection onto S5 x S7 (disc x interval x ball, closed form)."""
        if self.wrench_set is None:
            from mavts_controller.wrench_set import admissible_wrench_set  # local: ~0.5 s, only when first needed

            self.wrench_set = admissible_wrench_set(self._model, self._airframe)
        ws = self.wrench_set
        out = u.copy()
        rh = math.hypot(u[0], u[1])
        if rh > ws.F_m_h_N:
            out[0:2] *= ws.F_m_h_N / rh
        out[2] = min(max(u[2], -ws.F_z_centre_N - ws.F_m_z_N), -ws.F_z_centre_N + ws.F_m_z_N)
        rt = float(np.linalg.norm(u[3:]))
        if rt > ws.tau_m_Nm:
            out[3:] *= ws.tau_m_Nm / rt
        return out


_ALLOCATORS: dict[tuple[int, int], Allocator] = {}


def allocate(F_0d_N: ArrayLike, tau_0d_Nm: ArrayLike, model: SystemModel, airframe: Airframe) -> AllocationResult:
    """Module-level convenience: a cached :class:`Allocator` per (model, airframe)."""
    key = (id(model), id(airframe))
    alloc = _ALLOCATORS.get(key)
    if alloc is None:
        alloc = _ALLOCATORS[key] = Allocator(model, airframe)
    return alloc.allocate(F_0d_N, tau_0d_Nm)


def thrust_set_violation(thrust_vectors_N: ArrayLike, airframe: Airframe) -> float:
    """Largest violation of U_T over vehicles: max(|Y| - T_m, L_c |Y| + Y_z) [N], <= 0 inside."""
    Y = np.asarray(thrust_vectors_N, dtype=float)
    norm = np.linalg.norm(Y, axis=1)
    return float(max(np.max(norm - airframe.vehicle.max_thrust_N), np.max(airframe.joint_cos_min * norm + Y[:, 2])))


def vehicle_commands(
    result: AllocationResult,
    R0: ArrayLike,
    yaw_ref_rad: float | Sequence[float],
    previous: Sequence[VehicleCommand] | None = None,
    dt_s: float | None = None,
) -> list[VehicleCommand]:
    """Thrust and attitude commands (45)-(46) for every vehicle.

    Parameters
    ----------
    result : allocation of this tick.
    R0 : (3, 3) load attitude ({F_l} -> {E}).
    yaw_ref_rad : yaw reference psi_bar [rad] (one for all, or one per vehicle).
    previous, dt_s : last tick's commands and the tick [s]; if given, the
        commanded body rate is ``log(R_bar_prev^T R_bar)/dt`` (else zero).

    Notes
    -----
    ``T_i = |Y_i|``; ``b3 = -R0 Y_i / T_i``; ``b2 = (b3 x c)/|b3 x c|`` with
    ``c = (cos psi, sin psi, 0)``; ``b1 = b2 x b3``; ``R_bar_i = [b1 b2 b3]``.
    Sign decision: (46) as printed, ``b2 = c x b3``, gives a level vehicle the
    heading psi + pi (b1 = (-cos psi, -sin psi, 0)); ``b3 x c`` gives b1 along
    the projection of c, i.e. heading psi, as in geometric control.
    A vehicle with ``T_i`` at or below ``MIN_THRUST_FOR_DIRECTION_N`` keeps ``b3 = R0 e3``.
    """
    R0 = np.asarray(R0, dtype=float)
    Y = result.thrust_vectors_N
    n = Y.shape[0]
    if previous is not None and (dt_s is None or dt_s <= 0.0):
        raise ValueError(f"dt_s must be > 0 when previous commands are given, got {dt_s}")
    T = np.sqrt(np.einsum("ij,ij->i", Y, Y))
    b3 = _thrust_axes(Y, T, R0)
    b2 = _heading_axes(b3, yaw_ref_rad, R0)
    # R_bar_i = [b1 b2 b3] written column by column (np.stack's dispatch costs more than the copies)
    R_all = np.empty((n, 3, 3))
    R_all[:, :, 0] = _cross_rows(b2, b3)
    R_all[:, :, 1] = b2
    R_all[:, :, 2] = b3
    R_all.setflags(write=False)
    commands = []
    zero = np.zeros(3)
    zero.setflags(write=False)
    for i, T_i in enumerate(T.tolist()):
        R_cmd = R_all[i]
        rate = zero if previous is None else log_so3(previous[i].rotation_cmd.T @ R_cmd) / dt_s
        commands.append(VehicleCommand.trusted(R_cmd, rate, T_i))
    return commands


def _thrust_axes(Y: FloatArray, T_N: FloatArray, R0: FloatArray) -> FloatArray:
    """b3_i = -R0 Y_i / T_i [{E}], or R0 e3 for a vehicle without thrust to point."""
    b3 = -(Y @ R0.T)
    if T_N.min() > MIN_THRUST_FOR_DIRECTION_N:  # the usual case: one test instead of the masks
        b3 /= T_N[:, None]
        return b3
    low = T_N <= MIN_THRUST_FOR_DIRECTION_N
    b3[~low] /= T_N[~low, None]
    b3[low] = R0[:, 2]
    return b3


def _heading_axes(b3: FloatArray, yaw_ref_rad: float | Sequence[float], R0: FloatArray) -> FloatArray:
    """b2_i = (b3_i x c_i)/|b3_i x c_i| with c_i = (cos psi_i, sin psi_i, 0) [{E}]."""
    n = b3.shape[0]
    yaw = np.asarray(yaw_ref_rad, dtype=float)
    if yaw.ndim == 0:  # one heading for all: its direction once (np.cos/np.sin as for an array: same bits)
        c = np.array([[np.cos(yaw), np.sin(yaw), 0.0]])
    else:
        yaws = np.broadcast_to(yaw, (n,))
        c = np.zeros((n, 3))
        c[:, 0] = np.cos(yaws)
        c[:, 1] = np.sin(yaws)
    b2 = _cross_rows(b3, c)
    nb2 = np.sqrt(np.einsum("ij,ij->i", b2, b2))
    if nb2.min() < 1e-9:  # thrust axis along the yaw direction: use the load's x axis as heading
        degenerate = nb2 < 1e-9
        b2[degenerate] = _cross_rows(b3[degenerate], np.broadcast_to(R0[:, 0], (int(degenerate.sum()), 3)))
        nb2[degenerate] = np.linalg.norm(b2[degenerate], axis=1)
    b2 /= nb2[:, None]
    return b2


_NEXT = np.array([1, 2, 0])  # column k -> k+1 (mod 3)
_AFTER_NEXT = np.array([2, 0, 1])  # column k -> k+2 (mod 3)


def _cross_rows(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise a x b, (n, 3); ``b`` may be one row, broadcast to all.

    ``(a x b)_k = a_{k+1} b_{k+2} - a_{k+2} b_{k+1}`` on whole column permutations:
    the same products and differences as per column, in fewer numpy calls.
    """
    return a.take(_NEXT, 1) * b.take(_AFTER_NEXT, 1) - a.take(_AFTER_NEXT, 1) * b.take(_NEXT, 1)

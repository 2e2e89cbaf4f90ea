"""Rigid-body equations of motion of the MAVTS plant, (6), (10), (11), on CasADi SX.

The load and the n vehicles form one rigid body for translation and load rotation
(each vehicle's COM is the joint centre, so the vehicles move with the load), while
each vehicle rotates freely about its joint (no joint torque). This module writes
these equations symbolically so the plant can be compiled into one CasADi Function
per control period (see :mod:`mavts_plant.plant`), and integrates them with a
Runge-Kutta-Munthe-Kaas scheme that keeps every rotation on SO(3).

Frames: world {E} with z down and gravity +e3; load frame {F_l}; the system COM
frame {F_c} is parallel to {F_l}; vehicle body frames {O_i}.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

# Taylor coefficients of sin(t)/t and (1 - cos t)/t^2 in powers of t^2. Nine
# terms are exact to double precision for |t| <= 1 rad, which covers any
# per-step rotation of a plant step <= 1 ms below 1000 rad/s; a series avoids
# the 0/0 of the closed form that SX would evaluate in both if_else branches.
_SINC_SERIES = (1.0, -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362880.0,
                -1.0 / 39916800.0, 1.0 / 6227020800.0)
_COSC_SERIES = (0.5, -1.0 / 24.0, 1.0 / 720.0, -1.0 / 40320.0, 1.0 / 3628800.0,
                -1.0 / 479001600.0, 1.0 / 87178291200.0)
E3 = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class RigidBodyParams:
    """Mass properties of the MAVTS plant.

    Attributes
    ----------
    m_t_kg : float
        Total mass m_t = sum_{i=0}^n m_i, (8) [kg].
    M_t_kg_m2 : numpy.ndarray
        (3, 3) inertia of load + point masses about the system COM in {F_c}, (8) [kg m^2].
    l_m : numpy.ndarray
        (n, 3) joint positions relative to the system COM, l_i = w_i - w_c, in {F_c} [m].
    vehicle_mass_kg : float
        Mass of one vehicle m_i [kg].
    vehicle_inertia_kg_m2 : numpy.ndarray
        (3, 3) inertia M_i of one vehicle about its COM in {O_i} [kg m^2].
    gravity_m_s2 : float
        Gravitational acceleration g along +e3 of {E} [m/s^2]; 0 is allowed (tests).
    """

    m_t_kg: float
    M_t_kg_m2: np.ndarray
    l_m: np.ndarray
    vehicle_mass_kg: float
    vehicle_inertia_kg_m2: np.ndarray
    gravity_m_s2: float = 9.81
    n: int = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "M_t_kg_m2", np.array(self.M_t_kg_m2, dtype=float))
        object.__setattr__(self, "l_m", np.atleast_2d(np.array(self.l_m, dtype=float)))
        object.__setattr__(self, "vehicle_inertia_kg_m2", np.array(self.vehicle_inertia_kg_m2, dtype=float))
        object.__setattr__(self, "n", int(self.l_m.shape[0]))
        if not self.m_t_kg > 0.0:
            raise ValueError(f"m_t_kg = {self.m_t_kg} must be > 0")
        if not self.vehicle_mass_kg > 0.0:
            raise ValueError(f"vehicle_mass_kg = {self.vehicle_mass_kg} must be > 0")
        if self.l_m.shape[1] != 3 or self.n < 1:
            raise ValueError(f"l_m has shape {self.l_m.shape}, expected (n >= 1, 3)")
        for name in ("M_t_kg_m2", "vehicle_inertia_kg_m2"):
            inertia = getattr(self, name)
            if inertia.shape != (3, 3) or not np.allclose(inertia, inertia.T):
                raise ValueError(f"{name} must be a symmetric (3, 3) matrix, got {inertia.tolist()}")
            if np.linalg.eigvalsh(inertia).min() <= 0.0:
                raise ValueError(f"{name} must be positive definite, eigenvalues {np.linalg.eigvalsh(inertia)}")
        if self.gravity_m_s2 < 0.0:
            raise ValueError(f"gravity_m_s2 = {self.gravity_m_s2} must be >= 0")


@dataclass
class RigidBodySX:
    """Symbolic rigid-body state (not a parameter set; mutable on purpose).

    p_m [m; system COM in {E}], R0 [{F_l} -> {E}], v_m_s [m/s; {E}],
    w0_rad_s [rad/s; {F_l}], R [list of {O_i} -> {E}], w_rad_s [list, rad/s; {O_i}].
    """

    p_m: ca.SX
    R0: ca.SX
    v_m_s: ca.SX
    w0_rad_s: ca.SX
    R: list[ca.SX]
    w_rad_s: list[ca.SX]

    @property
    def n(self) -> int:
        return len(self.R)

    def euclidean(self) -> ca.SX:
        """The vector part (p, v, w0, w_1..w_n) of the state."""
        return ca.vertcat(self.p_m, self.v_m_s, self.w0_rad_s, *self.w_rad_s)

    def rotations(self) -> list[ca.SX]:
        return [self.R0, *self.R]

    @staticmethod
    def from_parts(euclidean: ca.SX, rotations: list[ca.SX]) -> "RigidBodySX":
        n = len(rotations) - 1
        return RigidBodySX(
            p_m=euclidean[0:3], v_m_s=euclidean[3:6], w0_rad_s=euclidean[6:9],
            R0=rotations[0], R=list(rotations[1:]),
            w_rad_s=[euclidean[9 + 3 * i: 12 + 3 * i] for i in range(n)])


def rigid_body_state_size(n: int) -> int:
    """Length of the flat rigid-body state: p, R0 (row-major), v, w0, then R_i, w_i per vehicle."""
    return 18 + 12 * n


def unpack_rigid_body(x: ca.SX, n: int) -> RigidBodySX:
    """Split a flat state (see :func:`rigid_body_state_size`) into a :class:`RigidBodySX`."""
    rotations = [mat_from_row_major(x[3:12])]
    omegas = []
    for i in range(n):
        base = 18 + 12 * i
        rotations.append(mat_from_row_major(x[base:base + 9]))
        omegas.append(x[base + 9:base + 12])
    euclid = ca.vertcat(x[0:3], x[12:15], x[15:18], *omegas)
    return RigidBodySX.from_parts(euclid, rotations)


def pack_rigid_body(state: RigidBodySX) -> ca.SX:
    """Inverse of :func:`unpack_rigid_body`."""
    parts = [state.p_m, row_major(state.R0), state.v_m_s, state.w0_rad_s]
    for R_i, w_i in zip(state.R, state.w_rad_s):
        parts += [row_major(R_i), w_i]
    return ca.vertcat(*parts)


def mat_from_row_major(x9: ca.SX) -> ca.SX:
    """3x3 matrix from 9 entries stored row by row (numpy's ``R.reshape(9)``)."""
    return ca.reshape(x9, 3, 3).T


def row_major(M: ca.SX) -> ca.SX:
    return ca.reshape(M.T, 9, 1)


def hat_sx(a: ca.SX) -> ca.SX:
    """Hat map (3): a^ b = a x b."""
    return ca.vertcat(ca.horzcat(0, -a[2], a[1]), ca.horzcat(a[2], 0, -a[0]), ca.horzcat(-a[1], a[0], 0))


def _series(coefficients: tuple[float, ...], t2: ca.SX) -> ca.SX:
    acc = coefficients[-1]
    for c in reversed(coefficients[:-1]):
        acc = c + t2 * acc
    return acc


def exp_so3_sx(u: ca.SX) -> ca.SX:
    """Rodrigues' formula exp(u^) = I + a u^ + b u^2 with series coefficients (valid |u| <= 1 rad)."""
    t2 = ca.dot(u, u)
    U = hat_sx(u)
    return ca.SX.eye(3) + _series(_SINC_SERIES, t2) * U + _series(_COSC_SERIES, t2) * (U @ U)


def dexpinv_sx(u: ca.SX, w: ca.SX) -> ca.SX:
    """Inverse right Jacobian of exp, to second order: u_dot = w + u x w / 2 + u x (u x w) / 12.

    For R(t) = R_k exp(u(t)^) with R_dot = R w^, this gives u_dot; the truncation is
    what a fourth-order Runge-Kutta-Munthe-Kaas method needs.
    """
    uxw = ca.cross(u, w)
    return w + 0.5 * uxw + ca.cross(u, uxw) / 12.0


def orthonormalise_sx(R: ca.SX) -> ca.SX:
    """One Newton step towards the polar factor, R (3I - R^T R) / 2.

    Removes the O(eps) drift of R^T R from I quadratically, so round-off never accumulates.
    """
    return 0.5 * R @ (3.0 * ca.SX.eye(3) - R.T @ R)


ForceFn = Callable[[RigidBodySX, float], tuple[list[ca.SX], list[ca.SX], ca.SX, ca.SX]]
"""(state, stage fraction c in [0, 1]) -> (forces F_i [N; {E}] at joint i, vehicle torques
tau_i [N m; {O_i}], extra load acceleration [m/s^2; {E}], extra load angular acceleration
[rad/s^2; {F_l}])."""


def rigid_body_rates(state: RigidBodySX, params: RigidBodyParams, forces_E_N: list[ca.SX],
                     torques_body_Nm: list[ca.SX], accel_E_m_s2: ca.SX, ang_accel_l_rad_s2: ca.SX
                     ) -> tuple[ca.SX, list[ca.SX]]:
    """Right-hand sides of (6), (10), (11).

    Returns
    -------
    euclid_dot : casadi.SX
        d/dt of (p, v, w0, w_1..w_n).
    body_rates : list of casadi.SX
        Body angular velocities (w0, w_1..w_n) driving R_dot = R w^.

    Notes
    -----
    With u0 = B Upsilon (13) and Upsilon_i = R0^T F_i:

    .. math::
        m_t \\dot v_0 = m_t g e_3 + \\sum_i F_i + m_t d_{0,t},\\quad
        M_t \\dot\\omega_0 = \\sum_i l_i \\times R_0^T F_i - \\omega_0\\times M_t\\omega_0 + M_t d_{0,r},

    and for each vehicle :math:`\\dot\\omega_i = M_i^{-1}(\\tau_i - \\omega_i\\times M_i\\omega_i) + d_{i,r}`
    (disturbances enter through ``accel_*`` and ``torques_body_Nm``).
    """
    g_e3 = ca.DM(params.gravity_m_s2 * E3)
    Mt = ca.DM(params.M_t_kg_m2)
    Mt_inv = ca.DM(np.linalg.inv(params.M_t_kg_m2))
    Mi = ca.DM(params.vehicle_inertia_kg_m2)
    Mi_inv = ca.DM(np.linalg.inv(params.vehicle_inertia_kg_m2))
    force_sum = ca.SX.zeros(3, 1)
    torque_l = ca.SX.zeros(3, 1)
    for i in range(state.n):
        force_sum = force_sum + forces_E_N[i]
        torque_l = torque_l + ca.cross(ca.DM(params.l_m[i]), state.R0.T @ forces_E_N[i])
    v_dot = g_e3 + force_sum / params.m_t_kg + accel_E_m_s2
    w0 = state.w0_rad_s
    w0_dot = Mt_inv @ (torque_l - ca.cross(w0, Mt @ w0)) + ang_accel_l_rad_s2
    w_dots = [Mi_inv @ (torques_body_Nm[i] - ca.cross(w_i, Mi @ w_i)) for i, w_i in enumerate(state.w_rad_s)]
    euclid_dot = ca.vertcat(state.v_m_s, v_dot, w0_dot, *w_dots)
    return euclid_dot, [w0, *state.w_rad_s]


def rkmk4_step(state: RigidBodySX, params: RigidBodyParams, force_fn: ForceFn, h_s: float) -> RigidBodySX:
    """One Runge-Kutta-Munthe-Kaas step (classical RK4 tableau) of length ``h_s`` [s].

    Notes
    -----
    Vector states use RK4. Each rotation is written R(t) = R_k exp(u(t)^) and u is
    integrated with the same stages through u_dot = dexp^{-1}_u(w) (:func:`dexpinv_sx`),
    so R_{k+1} = R_k exp(u_{k+1}^) is a rotation by construction (Munthe-Kaas 1999;
    fourth order). A final :func:`orthonormalise_sx` removes round-off.
    """
    e0 = state.euclidean()
    rot0 = state.rotations()
    k_rot = len(rot0)

    def stage(e: ca.SX, u_list: list[ca.SX], c: float) -> tuple[ca.SX, list[ca.SX]]:
        rots = [R @ exp_so3_sx(u) for R, u in zip(rot0, u_list)]
        st = RigidBodySX.from_parts(e, rots)
        forces, torques, acc, ang_acc = force_fn(st, c)
        e_dot, omegas = rigid_body_rates(st, params, forces, torques, acc, ang_acc)
        return e_dot, [dexpinv_sx(u, w) for u, w in zip(u_list, omegas)]

    zero = [ca.SX.zeros(3, 1) for _ in range(k_rot)]
    k1e, k1u = stage(e0, zero, 0.0)
    k2e, k2u = stage(e0 + 0.5 * h_s * k1e, [0.5 * h_s * k for k in k1u], 0.5)
    k3e, k3u = stage(e0 + 0.5 * h_s * k2e, [0.5 * h_s * k for k in k2u], 0.5)
    k4e, k4u = stage(e0 + h_s * k3e, [h_s * k for k in k3u], 1.0)
    e1 = e0 + h_s / 6.0 * (k1e + 2.0 * k2e + 2.0 * k3e + k4e)
    rot1 = [orthonormalise_sx(R @ exp_so3_sx(h_s / 6.0 * (a + 2.0 * b + 2.0 * c + d)))
            for R, a, b, c, d in zip(rot0, k1u, k2u, k3u, k4u)]
    return RigidBodySX.from_parts(e1, rot1)


def build_free_rigid_body_step(params: RigidBodyParams, h_s: float) -> ca.Function:
    """Function ``(x, F (3n) [N; {E}], tau (3n) [N m; {O_i}]) -> x_next`` with inputs held over the step.

    Used by the conservation tests and as the reference of the full plant step.
    """
    if not h_s > 0.0:
        raise ValueError(f"h_s = {h_s} must be > 0")
    n = params.n
    x = ca.SX.sym("x", rigid_body_state_size(n))
    F = ca.SX.sym("F", 3 * n)
    tau = ca.SX.sym("tau", 3 * n)

    def force_fn(_st: RigidBodySX, _c: float):
        return ([F[3 * i:3 * i + 3] for i in range(n)], [tau[3 * i:3 * i + 3] for i in range(n)],
                ca.SX.zeros(3, 1), ca.SX.zeros(3, 1))

    x_next = pack_rigid_body(rkmk4_step(unpack_rigid_body(x, n), params, force_fn, h_s))
    return ca.Function("free_rigid_body_step", [x, F, tau], [x_next], ["x", "F_N", "tau_Nm"], ["x_next"])


def pack_rigid_body_numeric(p_m, R0, v_m_s, w0_rad_s, R_list, w_list) -> np.ndarray:
    """Numeric counterpart of :func:`pack_rigid_body` (numpy in, flat float array out)."""
    parts = [np.asarray(p_m, float), np.asarray(R0, float).reshape(9), np.asarray(v_m_s, float),
             np.asarray(w0_rad_s, float)]
    for R_i, w_i in zip(R_list, w_list):
        parts += [np.asarray(R_i, float).reshape(9), np.asarray(w_i, float)]
    return np.concatenate(parts)

"""Robust adaptive attitude controller of one vehicle, paper (22)-(26) (inner loop).

The law is a pure function (:func:`attitude_law`) of arrays written against
a backend (:mod:`array_ops`), so the plant can evaluate it with numpy or
build a compiled CasADi function of the very same expressions
(:func:`attitude_law_casadi`). :class:`AdaptiveAttitudeController` adds the
state (the adaptive estimate ``b_a_hat``, eq. (26)) and its integration.

Sign convention (our derivation, documented in docs/model_and_sets.md):
with ``e_R = 1/2 (R^T R_d - R_d^T R)^vee`` as in (22) (note: minus Lee's
error), the kinematic outer loop (23) making ``Psi = 1/2 tr(I - R_d^T R)``
decrease is ``omega_r = R^T R_d omega_d + k_i1 e_R``; the paper prints
``- k_i1 e_R``, which matches the opposite sign of ``e_R``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mavts_controller.airframe import AttitudeGains
from mavts_controller.array_ops import NUMPY_OPS, casadi_ops
from mavts_controller.state import VehicleCommand

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class AttitudeLawOutput:
    """Result of one evaluation of (23)-(26).

    Attributes
    ----------
    torque_Nm : (3,) tau_i [N m; body {O_i}], eq. (25).
    b_a_hat_dot : d/dt of the adaptive estimate [rad/s^3], eq. (26).
    attitude_error : (3,) e_R,i (22) [-; body].
    rate_error_rad_s : (3,) omega_tilde = omega - omega_r [rad/s; body].
    """

    torque_Nm: Any
    b_a_hat_dot: Any
    attitude_error: Any
    rate_error_rad_s: Any


def attitude_law(
    R: Any,
    omega_rad_s: Any,
    R_d: Any,
    omega_d_rad_s: Any,
    omega_d_dot_rad_s2: Any,
    b_a_hat: Any,
    inertia_kg_m2: Any,
    gains: AttitudeGains,
    ops: Any = NUMPY_OPS,
) -> AttitudeLawOutput:
    """Evaluate the inner-loop law (23), (25) and adaptive law (26).

    Parameters
    ----------
    R, omega_rad_s : vehicle attitude ({O_i} -> {E}) and body rate [rad/s; {O_i}].
    R_d, omega_d_rad_s, omega_d_dot_rad_s2 : commanded attitude, its body rate
        ``(R_d^T dR_d/dt)^vee`` and rate derivative [commanded body frame].
    b_a_hat : adaptive disturbance estimate b_a^* [rad/s^2].
    inertia_kg_m2 : (3, 3) M_i.
    gains : k_i1, k_i2, eps, eps1, kappa1, gamma1.
    ops : :data:`array_ops.NUMPY_OPS` or :func:`array_ops.casadi_ops`.

    Notes
    -----
    With ``Q = R^T R_d``:

    * ``e_R = 1/2 (Q - Q^T)^vee`` (22)
    * ``omega_r = Q omega_d + k_i1 e_R`` (23), ``omega_tilde = omega - omega_r``
    * ``dQ/dt = -hat(omega) Q + Q hat(omega_d)``, ``de_R/dt = 1/2 (dQ - dQ^T)^vee``
    * ``domega_r/dt = dQ omega_d + Q domega_d + k_i1 de_R``
    * ``tau = M (domega_r - k_i2 omega_tilde - b_a^* tanh(omega_tilde/eps)) + omega x M omega`` (25)
    * ``db_a^*/dt = omega_tilde^T tanh(omega_tilde/eps1) / kappa1 - gamma1 b_a^*`` (26)

    so that ``domega_tilde = -k_i2 omega_tilde - b_a^* tanh(.) + d_i,r`` (24)
    and ``dPsi/dt = -k_i1 |e_R|^2 - e_R^T omega_tilde`` (A.11)-(A.13).
    """
    k1, k2 = gains.k_i1, gains.k_i2
    Q = ops.mtimes(ops.transpose(R), R_d)
    e_R = ops.vee(Q)
    omega_ff = ops.mtimes(Q, omega_d_rad_s)
    omega_r = omega_ff + k1 * e_R
    omega_tilde = omega_rad_s - omega_r
    dQ = -ops.mtimes(ops.hat(omega_rad_s), Q) + ops.mtimes(Q, ops.hat(omega_d_rad_s))
    de_R = ops.vee(dQ)
    domega_r = ops.mtimes(dQ, omega_d_rad_s) + ops.mtimes(Q, omega_d_dot_rad_s2) + k1 * de_R
    M_omega = ops.mtimes(inertia_kg_m2, omega_rad_s)
    accel = domega_r - k2 * omega_tilde - b_a_hat * ops.tanh(omega_tilde / gains.eps)
    torque = ops.mtimes(inertia_kg_m2, accel) + ops.cross(omega_rad_s, M_omega)
    b_dot = ops.dot(omega_tilde, ops.tanh(omega_tilde / gains.eps1)) / gains.kappa1 - gains.gamma1 * b_a_hat
    return AttitudeLawOutput(torque, b_dot, e_R, omega_tilde)


def attitude_law_casadi(inertia_kg_m2: ArrayLike, gains: AttitudeGains, symbol: str = "SX") -> Any:
    """CasADi ``Function`` of the same law, for a compiled plant.

    Inputs ``(R[3x3], omega[3], R_d[3x3], omega_d[3], omega_d_dot[3], b_a_hat)``,
    outputs ``(torque_Nm[3], b_a_hat_dot)``; gains and inertia are baked in.
    """
    ops = casadi_ops()
    ca = ops.ca
    sym = getattr(ca, symbol)
    R, R_d = sym.sym("R", 3, 3), sym.sym("R_d", 3, 3)
    w, wd, wdd = sym.sym("omega", 3), sym.sym("omega_d", 3), sym.sym("omega_d_dot", 3)
    b = sym.sym("b_a_hat")
    out = attitude_law(R, w, R_d, wd, wdd, b, ca.DM(np.asarray(inertia_kg_m2, dtype=float)), gains, ops)
    return ca.Function(
        "attitude_law",
        [R, w, R_d, wd, wdd, b],
        [out.torque_Nm, out.b_a_hat_dot],
        ["R", "omega", "R_d", "omega_d", "omega_d_dot", "b_a_hat"],
        ["torque_Nm", "b_a_hat_dot"],
    )


class AdaptiveAttitudeController:
    """Stateful inner loop of one vehicle: (25) with the adaptive estimate (26).

    Parameters
    ----------
    inertia_kg_m2 : (3, 3) vehicle inertia M_i [kg m^2; {O_i}].
    gains : attitude gains (22)-(26).
    b_a_hat_initial : initial estimate b_a^*(0) >= 0 [rad/s^2].
    """

    def __init__(self, inertia_kg_m2: ArrayLike, gains: AttitudeGains, b_a_hat_initial: float = 0.0) -> None:
        M = np.array(inertia_kg_m2, dtype=float)
        if M.shape != (3, 3):
            raise ValueError(f"inertia_kg_m2 must have shape (3, 3), got {M.shape}")
        if b_a_hat_initial < 0.0:
            raise ValueError(f"b_a_hat_initial must be >= 0, got {b_a_hat_initial}")
        self._inertia = M
        self._gains = gains
        self._b0 = float(b_a_hat_initial)
        self.b_a_hat = self._b0
        self.last: AttitudeLawOutput | None = None

    def reset(self) -> None:
        """Forget the adaptive estimate (back to ``b_a_hat_initial``)."""
        self.b_a_hat = self._b0
        self.last = None

    def update(self, R: ArrayLike, omega_rad_s: ArrayLike, command: VehicleCommand, dt_s: float) -> FloatArray:
        """Torque [N m; {O_i}] for this tick; advances ``b_a_hat`` by ``dt_s``.

        The estimate is integrated with explicit Euler and kept >= 0 (the
        sigma-modification of (26) already keeps it non-negative in continuous
        time; the clip removes the discretisation overshoot).
        """
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        out = attitude_law(
            np.asarray(R, dtype=float),
            np.asarray(omega_rad_s, dtype=float),
            command.rotation_cmd,
            command.body_rate_cmd_rad_s,
            command.angular_accel_cmd_rad_s2,
            self.b_a_hat,
            self._inertia,
            self._gains,
        )
        self.b_a_hat = max(0.0, self.b_a_hat + dt_s * float(out.b_a_hat_dot))
        self.last = out
        return np.asarray(out.torque_Nm, dtype=float)

"""Ancillary (tube) feedback of the load, paper (32)-(34), frame-consistent form.

Given the measured load state and the nominal point from the NMPC, returns the
commanded wrench ``u_0,d = (F_0,d, tau_0,d)`` in the system COM frame {F_c}.

Our form of (32)-(34) (derivation in docs/model_and_sets.md, section "Tube")
---------------------------------------------------------------------------
With ``Q = R0^T R_bar0`` (nominal body -> actual body):

* attitude error ``e = 1/2 (Q - Q^T)^vee`` (= ``so3.attitude_error(R0, R_bar0)``)
* (32) ``omega_r = Q omega_bar + k1 e``  (the paper's "- k1 e" belongs to the
  opposite sign of e; the nominal rate is carried into the actual body frame)
* (33) ``tau_0d = M_t domega_r + omega_r x M_t omega_r - k2 (omega0 - omega_r)`` with
  ``domega_r = -omega0 x (Q omega_bar) + Q domega_bar + k1 de``, ``de = 1/2 (dQ - dQ^T)^vee``,
  ``dQ = -hat(omega0) Q + Q hat(omega_bar)``
* (34) ``F_0d = F_bar0 - R0^T (k3 (p0 - p_bar0) + k4 (v0 - v_bar0))``: the
  position/velocity errors live in {E}, so the PD force is rotated into the
  body frame; the paper adds them to the body-frame force unrotated.

Then ``d(v0 - v_bar0)/dt = -(k3 p_tilde + k4 v_tilde)/m_t + (R0 - R_bar0) F_bar0/m_t + d_t``
(linear, isotropic) and ``M_t de_omega = -k2 e_omega + (eta2(omega_r) - eta2(omega0)) + M_t d_r``.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from mavts_controller.airframe import Gains, SystemModel
from mavts_controller.mpc.model import hat_sx
from mavts_controller.state import LoadState

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class NominalPoint:
    """Nominal state and input at one instant (from the NMPC, (21)).

    Attributes
    ----------
    position_m : (3,) p_bar0 [m; {E}].
    rotation : (3, 3) R_bar0 ({F_l} nominal -> {E}).
    velocity_m_s : (3,) v_bar0 [m/s; {E}].
    angular_velocity_rad_s : (3,) omega_bar0 [rad/s; nominal body].
    force_N : (3,) F_bar0 [N; nominal body {F_c}].
    torque_Nm : (3,) tau_bar0 [N m; nominal body].
    angular_accel_rad_s2 : (3,) d omega_bar0/dt [rad/s^2; nominal body]
        (from (21): ``M_t^{-1} (tau_bar - omega_bar x M_t omega_bar)``).
    """

    position_m: FloatArray
    rotation: FloatArray
    velocity_m_s: FloatArray
    angular_velocity_rad_s: FloatArray
    force_N: FloatArray
    torque_Nm: FloatArray
    angular_accel_rad_s2: FloatArray

    def __post_init__(self) -> None:
        shapes = {
            "position_m": (3,),
            "rotation": (3, 3),
            "velocity_m_s": (3,),
            "angular_velocity_rad_s": (3,),
            "force_N": (3,),
            "torque_Nm": (3,),
            "angular_accel_rad_s2": (3,),
        }
        for name, shape in shapes.items():
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != shape:
                raise ValueError(f"NominalPoint.{name} must have shape {shape}, got {arr.shape}")
            object.__setattr__(self, name, arr)

    @classmethod
    def trusted(cls, position_m: FloatArray, rotation: FloatArray, velocity_m_s: FloatArray,
                angular_velocity_rad_s: FloatArray, force_N: FloatArray, torque_Nm: FloatArray,
                angular_accel_rad_s2: FloatArray) -> "NominalPoint":
        """Build without the shape checks, for the controller's tick whose arrays come
        from a Function of fixed output sizes (seven np.asarray calls saved)."""
        obj = object.__new__(cls)
        obj.__dict__.update(position_m=position_m, rotation=rotation, velocity_m_s=velocity_m_s,
                            angular_velocity_rad_s=angular_velocity_rad_s, force_N=force_N,
                            torque_Nm=torque_Nm, angular_accel_rad_s2=angular_accel_rad_s2)
        return obj


def nominal_angular_accel(
    omega_bar_rad_s: ArrayLike, tau_bar_Nm: ArrayLike, model: SystemModel
) -> FloatArray:
    """d omega_bar/dt of the nominal dynamics (21) [rad/s^2; nominal body]."""
    w = np.asarray(omega_bar_rad_s, dtype=float)
    M = model.M_t_kg_m2
    return model.M_t_inv @ (np.asarray(tau_bar_Nm, dtype=float) - np.cross(w, M @ w))


def _hat(v: FloatArray) -> FloatArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _vee_skew(S: FloatArray) -> FloatArray:
    return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    # Explicit formula: np.cross costs ~10x more for 3-vectors.
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _vee_skew_sx(S: ca.SX) -> ca.SX:
    return 0.5 * ca.vertcat(S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1])


_NUMPY_OPS = (_hat, _vee_skew, _cross)
_SX_OPS = (hat_sx, _vee_skew_sx, ca.cross)


def _ancillary_law(p0, R0, v0, omega0, p_bar, R_bar, v_bar, w_bar, F_bar, w_dot_bar, M_t, gains: Gains, ops):
    """(32)-(34) in our form (module docstring), written once for numpy arrays and CasADi SX alike.

    ``ops`` = (hat, vee of the skew part, cross) for the kind of the arguments; ``M_t`` is
    a numpy array for numpy arguments and a DM for SX ones. Returns ``(F_0d, tau_0d)``.
    """
    hat, vee_skew, cross = ops
    Q = R0.T @ R_bar
    e = vee_skew(Q)
    wb_body = Q @ w_bar
    omega_r = wb_body + gains.k1 * e
    e_omega = omega0 - omega_r
    dQ = Q @ hat(w_bar) - hat(omega0) @ Q
    de = vee_skew(dQ)
    domega_r = -cross(omega0, wb_body) + Q @ w_dot_bar + gains.k1 * de
    tau = M_t @ domega_r + cross(omega_r, M_t @ omega_r) - gains.k2 * e_omega
    pd_world = gains.k3 * (p0 - p_bar) + gains.k4 * (v0 - v_bar)
    F = F_bar - R0.T @ pd_world
    return F, tau


def ancillary_wrench_arrays(
    p0: FloatArray,
    R0: FloatArray,
    v0: FloatArray,
    omega0: FloatArray,
    nominal: NominalPoint,
    M_t: FloatArray,
    m_t_kg: float,
    gains: Gains,
) -> tuple[FloatArray, FloatArray]:
    """Array form of :func:`ancillary_wrench` (no validation)."""
    del m_t_kg  # the PD gains k3, k4 are forces per metre / per m/s already
    return _ancillary_law(p0, R0, v0, omega0, nominal.position_m, nominal.rotation, nominal.velocity_m_s,
                          nominal.angular_velocity_rad_s, nominal.force_N, nominal.angular_accel_rad_s2,
                          M_t, gains, _NUMPY_OPS)


def ancillary_wrench_sx(p0: ca.SX, R0: ca.SX, v0: ca.SX, omega0: ca.SX, p_bar: ca.SX, R_bar: ca.SX,
                        v_bar: ca.SX, w_bar: ca.SX, F_bar: ca.SX, w_dot_bar: ca.SX,
                        M_t: FloatArray, gains: Gains) -> tuple[ca.SX, ca.SX]:
    """:func:`ancillary_wrench_arrays` on CasADi symbols (R0, R_bar as (3, 3)), to compile it
    with the nominal into one Function (the controller's tick; ~30 us of numpy calls otherwise)."""
    return _ancillary_law(p0, R0, v0, omega0, p_bar, R_bar, v_bar, w_bar, F_bar, w_dot_bar,
                          ca.DM(np.asarray(M_t, dtype=float)), gains, _SX_OPS)


def ancillary_wrench(
    load_state: LoadState, nominal: NominalPoint, model: SystemModel, gains: Gains
) -> tuple[FloatArray, FloatArray]:
    """Commanded wrench (33)-(34) that keeps the load in the tube around the nominal.

    Parameters
    ----------
    load_state : measured load state (p0 [m; {E}], R0, v0 [m/s; {E}], omega0 [rad/s; {F_l}]).
    nominal : nominal point from the NMPC.
    model : system model (M_t, m_t).
    gains : k1..k4.

    Returns
    -------
    F_0d_N : (3,) commanded force [N; {F_c}].
    tau_0d_Nm : (3,) commanded torque [N m; {F_c}].
    """
    return ancillary_wrench_arrays(
        load_state.position_m,
        load_state.rotation,
        load_state.velocity_m_s,
        load_state.angular_velocity_rad_s,
        nominal,
        model.M_t_kg_m2,
        model.m_t_kg,
        gains,
    )

"""CasADi expressions of the nominal load dynamics (21) for the NMPC (42).

The nominal state is ``x = (p̄, vec R̄0, v̄, ω̄) ∈ R^18``:

* ``p̄``  [m; world frame {E}, z down], position of the system COM,
* ``vec R̄0`` the 9 entries of the rotation {F_l} -> {E}, row-major,
* ``v̄``  [m/s; {E}],
* ``ω̄``  [rad/s; load frame {F_l}].

The input is ``u = (F̄0, τ̄0) ∈ R^6`` [N, N·m; body frame {F_c}].

The rotation matrix is carried whole (9 numbers) instead of a minimal
parametrisation: it is global and singularity free (the paper's point), the
load's tilt ``e3ᵀR̄0e3 = R̄0[2, 2]`` is then *linear* in the state, and the
attitude cost ``½ tr(I − R̄dᵀR̄0) = ¼‖R̄0 − R̄d‖_F²`` is a sum of squares, which
the Gauss-Newton SQP needs. RK4 leaves R̄0 off SO(3) by O(dt⁵‖ω‖⁵) per step
(< 1e-7 for dt = 0.1 s, ‖ω‖ ≤ 1 rad/s); the controller re-projects the
nominal onto SO(3) each sample.

These functions are pure: they take CasADi SX/MX (or numpy via the
``*_numpy`` helpers) and return expressions; nothing here builds a solver.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

STATE_DIM = 18
"""Length of the nominal state vector x̄."""
INPUT_DIM = 6
"""Length of the nominal wrench input ū = (F̄0, τ̄0)."""

POS = slice(0, 3)
ROT = slice(3, 12)
VEL = slice(12, 15)
OMEGA = slice(15, 18)
FORCE = slice(0, 3)
TORQUE = slice(3, 6)


def rotation_of(x: ca.SX) -> ca.SX:
    """Return R̄0 (3, 3) from a state vector whose entries 3..11 are row-major."""
    # casadi reshapes column-major, so the transpose reads the entries row by row.
    return ca.reshape(x[ROT], 3, 3).T


def hat_sx(w: ca.SX) -> ca.SX:
    """Hat map (3) for CasADi vectors."""
    return ca.vertcat(
        ca.horzcat(0, -w[2], w[1]),
        ca.horzcat(w[2], 0, -w[0]),
        ca.horzcat(-w[1], w[0], 0),
    )


def vee_sx(S: ca.SX) -> ca.SX:
    """Vee map, inverse of :func:`hat_sx` on skew matrices."""
    return ca.vertcat(S[2, 1], S[0, 2], S[1, 0])


def attitude_error_sx(R: ca.SX, R_d: ca.SX) -> ca.SX:
    """e_R = ½(R_dᵀR − RᵀR_d)^∨, symbolic; the sign convention is stated in :mod:`mavts_controller.mpc.terminal`."""
    return 0.5 * vee_sx(R_d.T @ R - R.T @ R_d)


def continuous_dynamics(x: ca.SX, u: ca.SX, m_t_kg: float, M_t_kg_m2: np.ndarray,
                        gravity_m_s2: float) -> ca.SX:
    """Nominal dynamics (21): ẋ̄ = f(x̄, ū).

    Notes
    -----
    ``ṗ = v``, ``Ṙ0 = R0 ω̂0`` (10), ``v̇ = g e3 + R0 F0 / m_t``,
    ``ω̇ = M_t⁻¹(τ0 − ω0 × M_t ω0)`` (21); the position error
    ``p_e = p − p_d`` of (19) has the same derivative as ``p`` since the goal
    is constant over the horizon.
    """
    M = ca.DM(np.asarray(M_t_kg_m2, dtype=float))
    M_inv = ca.DM(np.linalg.inv(np.asarray(M_t_kg_m2, dtype=float)))
    R = rotation_of(x)
    v = x[VEL]
    w = x[OMEGA]
    F = u[FORCE]
    tau = u[TORQUE]
    R_dot = R @ hat_sx(w)
    e3 = ca.DM([0.0, 0.0, 1.0])
    v_dot = gravity_m_s2 * e3 + (R @ F) / m_t_kg
    w_dot = M_inv @ (tau - ca.cross(w, M @ w))
    return ca.vertcat(v, ca.reshape(R_dot.T, 9, 1), v_dot, w_dot)


def rk4_step(f: ca.Function, x: ca.SX, u: ca.SX, dt_s: float) -> ca.SX:
    """One classical Runge-Kutta step of ``ẋ = f(x, u)`` with ``u`` held (ZOH)."""
    k1 = f(x, u)
    k2 = f(x + 0.5 * dt_s * k1, u)
    k3 = f(x + 0.5 * dt_s * k2, u)
    k4 = f(x + dt_s * k3, u)
    return x + (dt_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def dynamics_function(m_t_kg: float, M_t_kg_m2: np.ndarray, gravity_m_s2: float) -> ca.Function:
    """CasADi Function ``f(x[18], u[6]) -> ẋ[18]`` of (21)."""
    x = ca.SX.sym("x", STATE_DIM)
    u = ca.SX.sym("u", INPUT_DIM)
    return ca.Function("f_nominal", [x, u],
                       [continuous_dynamics(x, u, m_t_kg, M_t_kg_m2, gravity_m_s2)],
                       ["x", "u"], ["xdot"])


def discrete_function(m_t_kg: float, M_t_kg_m2: np.ndarray, gravity_m_s2: float,
                      dt_s: float) -> ca.Function:
    """CasADi Function ``F(x, u) -> x⁺``: one RK4 step of length ``dt_s`` [s]."""
    f = dynamics_function(m_t_kg, M_t_kg_m2, gravity_m_s2)
    x = ca.SX.sym("x", STATE_DIM)
    u = ca.SX.sym("u", INPUT_DIM)
    return ca.Function("F_rk4", [x, u], [rk4_step(f, x, u, dt_s)], ["x", "u"], ["x_next"])


def pack_state(position_m: np.ndarray, rotation: np.ndarray, velocity_m_s: np.ndarray,
               angular_velocity_rad_s: np.ndarray) -> np.ndarray:
    """Stack a nominal state into the 18-vector layout used by the NMPC."""
    return np.concatenate([
        np.asarray(position_m, dtype=float).reshape(3),
        np.asarray(rotation, dtype=float).reshape(9),
        np.asarray(velocity_m_s, dtype=float).reshape(3),
        np.asarray(angular_velocity_rad_s, dtype=float).reshape(3),
    ])


def unpack_state(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`pack_state`: (p [m], R (3, 3), v [m/s], ω [rad/s])."""
    x = np.asarray(x, dtype=float).reshape(STATE_DIM)
    return x[POS].copy(), x[ROT].reshape(3, 3).copy(), x[VEL].copy(), x[OMEGA].copy()


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # explicit formula on Python floats: np.cross costs ~10x more for 3-vectors (hot path at 100 Hz)
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def dynamics_numpy(x: np.ndarray, u: np.ndarray, m_t_kg: float, M_t_kg_m2: np.ndarray,
                   gravity_m_s2: float, M_t_inv: np.ndarray | None = None) -> np.ndarray:
    """numpy twin of :func:`continuous_dynamics` (used between MPC samples).

    ``M_t_inv`` (optional) is the precomputed inverse of ``M_t_kg_m2``.
    """
    x = np.asarray(x, dtype=float)
    R = x[ROT].reshape(3, 3)
    # hat(w) from Python floats: the same entries, without indexing numpy scalars (5 calls per tick)
    w0, w1, w2 = x[OMEGA].tolist()
    w_hat = np.array([[0.0, -w2, w1], [w2, 0.0, -w0], [-w1, w0, 0.0]])
    xdot = np.empty(STATE_DIM)
    xdot[POS] = x[VEL]
    xdot[ROT] = (R @ w_hat).reshape(9)
    xdot[VEL] = R @ u[FORCE] / m_t_kg
    xdot[VEL.stop - 1] += gravity_m_s2
    xdot[OMEGA] = angular_accel_numpy(x[OMEGA], u[TORQUE], M_t_kg_m2, M_t_inv)
    return xdot


def angular_accel_numpy(w: np.ndarray, tau: np.ndarray, M_t_kg_m2: np.ndarray,
                        M_t_inv: np.ndarray | None = None) -> np.ndarray:
    """ω̇ = M_t⁻¹(τ − ω × M_t ω) of (21) in numpy [rad/s²; {F_l}] (the ω rows of :func:`dynamics_numpy`)."""
    M_inv = np.linalg.inv(M_t_kg_m2) if M_t_inv is None else M_t_inv
    return M_inv @ (tau - _cross(w, M_t_kg_m2 @ w))


def rk4_numpy(x: np.ndarray, u: np.ndarray, dt_s: float, m_t_kg: float,
              M_t_kg_m2: np.ndarray, gravity_m_s2: float,
              M_t_inv: np.ndarray | None = None) -> np.ndarray:
    """One RK4 step of (21) in numpy with ``u`` held over ``dt_s`` [s]."""
    M_inv = np.linalg.inv(M_t_kg_m2) if M_t_inv is None else M_t_inv
    args = (m_t_kg, M_t_kg_m2, gravity_m_s2, M_inv)
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    k1 = dynamics_numpy(x, u, *args)
    k2 = dynamics_numpy(x + 0.5 * dt_s * k1, u, *args)
    k3 = dynamics_numpy(x + 0.5 * dt_s * k2, u, *args)
    k4 = dynamics_numpy(x + dt_s * k3, u, *args)
    return x + (dt_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

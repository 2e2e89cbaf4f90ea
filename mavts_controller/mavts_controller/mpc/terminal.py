"""The terminal laws (47)-(48), (51)-(52) and the values V_r, V_t of Props. 3, 4: their one implementation.

The NMPC uses them for the warm-start tail (E.1), the cold-start roll-out and the terminal-controller fallback;
they work on the 18-vector of :mod:`mavts_controller.mpc.model`, and the transcription's terminal constraint
(``problem.terminal_values``) is the same V_r, V_t written symbolically (``test_nmpc`` checks they agree). The
sets Ω_r, Ω_t these laws keep invariant are sized in :mod:`mavts_controller.terminal`.

Sign convention of the attitude error (the only place it is stated)
-------------------------------------------------------------------
``e_R = ½(R_dᵀR − RᵀR_d)^∨`` (Lee et al.), the negative of the paper's ē_R = ½(R̄e − R̄eᵀ)^∨ with
R̄e = R̄ᵀR̄d and of ``so3.attitude_error(R, R_d)``. With it ``d/dt ½tr(I − R_dᵀR) = ωᵀe_R``, so (47) written
as ``ω_d = −k6 e_R`` makes ½tr(I − R_dᵀR) decrease; with the paper's sign taken literally, (47) would make it
grow (a sign slip like those PAPER-NOTES lists; ``test_paper_sign_of_e_R_would_diverge`` shows it). Everything that
evaluates (47)-(48) or V_r, numeric or symbolic (``model.attitude_error_sx``), uses this e_R.
"""

from __future__ import annotations

import numpy as np

from mavts_controller.mpc import model as nm
from mavts_controller.mpc.types import MpcConstraints, MpcWeights, NominalModel

E3 = np.array([0.0, 0.0, 1.0])


def _vee(S: np.ndarray) -> np.ndarray:
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def attitude_error_lee(R: np.ndarray, R_d: np.ndarray) -> np.ndarray:
    """e_R = ½(R_dᵀR − RᵀR_d)^∨ in the body frame of R (|e_R| = sin θ)."""
    return 0.5 * _vee(R_d.T @ R - R.T @ R_d)


def terminal_values(x: np.ndarray, p_d: np.ndarray, R_d: np.ndarray,
                    weights: MpcWeights) -> tuple[float, float]:
    """(V_r, V_t) of Props. 3, 4 at the 18-vector x.

    Notes
    -----
    ``V_r = ½tr(I − R_dᵀR) + ½h11‖ω + k6 e_R‖²``,
    ``V_t = ½(h21‖p_e‖² + h22‖v + k8 p_e‖²)``.
    """
    p, R, v, w = nm.unpack_state(x)
    e_R = attitude_error_lee(R, R_d)
    p_e = p - p_d
    V_r = 0.5 * (3.0 - float(np.sum(R_d * R))) + 0.5 * weights.h11 * float(
        np.sum((w + weights.k6 * e_R) ** 2))
    V_t = 0.5 * (weights.h21 * float(p_e @ p_e)
                 + weights.h22 * float(np.sum((v + weights.k8 * p_e) ** 2)))
    return V_r, V_t


def terminal_wrench(x: np.ndarray, p_d: np.ndarray, R_d: np.ndarray, weights: MpcWeights,
                    model: NominalModel) -> np.ndarray:
    """Terminal laws (47)-(48) and (51)-(52): ū = (F̄0 [N], τ̄0 [N·m]) in {F_c}.

    Notes
    -----
    Rotation: ``ω_d = −k6 e_R``, ``ė_R = ½(tr(RᵀR_d) I − RᵀR_d) ω``,
    ``τ = −k7 M_t(ω − ω_d) + ω × M_t ω + M_t ω̇_d`` so that
    ``d/dt(ω − ω_d) = −k7 (ω − ω_d)`` (49).
    Translation: ``v_d = −k8 p_e``, ``F = −k9 m_t Rᵀ(v − v_d) − m_t Rᵀ g e3
    + m_t Rᵀ v̇_d`` with ``v̇_d = −k8 v``.
    """
    p, R, v, w = nm.unpack_state(x)
    M = model.M_t_kg_m2
    m = model.m_t_kg
    e_R = attitude_error_lee(R, R_d)
    w_d = -weights.k6 * e_R
    RtRd = R.T @ R_d
    e_R_dot = 0.5 * (np.trace(RtRd) * np.eye(3) - RtRd) @ w
    w_d_dot = -weights.k6 * e_R_dot
    tau = -weights.k7 * M @ (w - w_d) + np.cross(w, M @ w) + M @ w_d_dot
    p_e = p - p_d
    v_d = -weights.k8 * p_e
    v_d_dot = -weights.k8 * v
    F = R.T @ (-weights.k9 * m * (v - v_d) - m * model.gravity_m_s2 * E3 + m * v_d_dot)
    return np.concatenate([F, tau])


def saturate_wrench(u: np.ndarray, constraints: MpcConstraints) -> np.ndarray:
    """Project ū = (F̄0, τ̄0) onto Ū = S̄5 × S̄7 (44) component-wise.

    The disc and the ball are projected radially, F̄z is clipped; each part
    is the Euclidean projection onto its own factor of the product set.
    """
    c = constraints
    out = np.array(u, dtype=float).reshape(nm.INPUT_DIM)
    d = out[0:2] - c.force_h_centre_N
    r = float(np.linalg.norm(d))
    if r > c.force_h_radius_N:
        out[0:2] = c.force_h_centre_N + d * (c.force_h_radius_N / r)
    out[2] = min(max(out[2], c.force_z_min_N), c.force_z_max_N)
    t = float(np.linalg.norm(out[3:6]))
    if t > c.torque_max_Nm:
        out[3:6] *= c.torque_max_Nm / t
    return out

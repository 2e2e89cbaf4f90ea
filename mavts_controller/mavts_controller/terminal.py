"""Terminal sets Ω_r, Ω_t of Props. 3, 4: the gain conditions and the levels ε_r, ε_t.

The terminal laws (47)-(48), (51)-(52) and the values V_r, V_t they decrease live once, in
:mod:`mavts_controller.mpc.terminal` (with the sign convention of the attitude error); this module sizes the
sets in which those laws keep the nominal input inside Ū and the nominal rate under ω̄max.

* ``V_r = Psi + h11/2 |omega_e|^2``, ``Psi = 1/2 tr(I - R_d^T R)``, ``omega_e = omega - omega_d``;
  ``Omega_r = {V_r <= eps_r}``.
* ``V_t = 1/2 (h21 |p_e|^2 + h22 |v_e|^2)``, ``v_e = v + k8 p_e``; ``Omega_t = {V_t <= eps_t^2}``.

Levels (ours, derived in docs/model_and_sets.md "Terminal sets")
  Invariance needs ``4 k6 k7 h11 > 1`` and ``4 k8 k9 h22 > h21`` (negative
  definite dV). On Omega_r: ``|e| <= sqrt(eps(2 - eps))`` (eps <= 1),
  ``|omega_e| <= sqrt(2 eps/h11)``, ``|omega| <= W``, and
  ``|tau| <= |M|(k7 |omega_e| + k6 W) + c2 W^2`` with ``c2 = max_|u|=1 |u x M u|``.
  ``eps_r`` is the largest level with ``|tau| <= tau_bar_m`` and ``W <= omega_bar_max``.
  On Omega_t the commanded acceleration ``a = -(k8 + k9) v_e + k8^2 p_e`` has
  ``|a| <= sqrt(2) eps K``, ``K = sqrt((k8+k9)^2/h22 + k8^4/h21)``, and
  ``eps_t = min(F_bar_m_h - m g sin(theta_max), F_bar_m_z - d_z)/(sqrt(2) m K)``
  (Prop. 4's ``eps_t`` with its ``h11`` read as ``h21``, PAPER-NOTES 6).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from mavts_controller.airframe import Airframe, Gains, SystemModel

BISECTION_STEPS = 80
PSI_MAX = 2.0  # 1/2 tr(I - R_d^T R) <= 2 on SO(3)


def gyroscopic_constant(M_t: np.ndarray) -> float:
    """``c2 = max_{|u|=1} |u x M u|`` [kg m^2] (so ``|w x M w| <= c2 |w|^2``); equals (l_max - l_min)/2."""
    lam = np.linalg.eigvalsh(np.asarray(M_t, dtype=float))
    return 0.5 * float(lam[-1] - lam[0])


def check_terminal_gains(gains: Gains) -> None:
    """Invariance conditions of Omega_r, Omega_t; ValueError names the failing one."""
    if 4.0 * gains.k6 * gains.k7 * gains.h11 <= 1.0:
        raise ValueError(f"Prop. 3 condition 4 k6 k7 h11 = {4 * gains.k6 * gains.k7 * gains.h11:.4g} must be > 1")
    if 4.0 * gains.k8 * gains.k9 * gains.h22 <= gains.h21:
        raise ValueError(
            f"Prop. 4 condition 4 k8 k9 h22 = {4 * gains.k8 * gains.k9 * gains.h22:.4g} must be > h21 = {gains.h21}"
        )


def _rot_bounds(eps: float, M_norm: float, c2: float, g: Gains) -> tuple[float, float]:
    e_max = math.sqrt(eps * (2.0 - eps)) if eps <= 1.0 else 1.0
    w_e = math.sqrt(2.0 * eps / g.h11)
    W = w_e + g.k6 * e_max
    return M_norm * (g.k7 * w_e + g.k6 * W) + c2 * W * W, W


def rotational_level(M_t: np.ndarray, gains: Gains, tau_bar_m_Nm: float, omega_bar_max_rad_s: float) -> float:
    """eps_r: largest level of Omega_r whose law (48) stays in S7_bar and under omega_bar_max."""
    check_terminal_gains(gains)
    M_norm = float(np.linalg.norm(M_t, 2))
    c2 = gyroscopic_constant(M_t)

    def ok(eps: float) -> bool:
        T, W = _rot_bounds(eps, M_norm, c2, gains)
        return T <= tau_bar_m_Nm and W <= omega_bar_max_rad_s

    lo, hi = 0.0, PSI_MAX
    if ok(hi):
        return hi
    for _ in range(BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    if lo <= 0.0:
        raise ValueError(
            f"Omega_r is empty: tau_bar_m = {tau_bar_m_Nm} N m, omega_bar_max = {omega_bar_max_rad_s} rad/s"
        )
    return lo


def translational_level(
    m_t_kg: float, gravity_m_s2: float, gains: Gains, F_bar_m_h_N: float, F_bar_m_z_N: float,
    F_z_centre_N: float, tilt_cos_min: float, tilt_cos_max: float,
) -> float:
    """eps_t of Prop. 4 (ours, see module notes) [sqrt of V_t units]."""
    check_terminal_gains(gains)
    K = math.sqrt((gains.k8 + gains.k9) ** 2 / gains.h22 + gains.k8**4 / gains.h21)
    mg = m_t_kg * gravity_m_s2
    lateral = F_bar_m_h_N - mg * math.sqrt(max(0.0, 1.0 - tilt_cos_min**2))
    vertical = F_bar_m_z_N - max(abs(F_z_centre_N - mg * tilt_cos_min), abs(F_z_centre_N - mg * tilt_cos_max))
    room = min(lateral, vertical)
    if room <= 0.0:
        raise ValueError(
            f"Omega_t is empty: force room {room:.4g} N (lateral {lateral:.4g}, vertical {vertical:.4g}), bound > 0"
        )
    return room / (math.sqrt(2.0) * m_t_kg * K)


def terminal_levels(
    model: SystemModel, airframe: Airframe, wrench_set: object, tube_radii: object, tight: Any, weights: Any = None
) -> tuple[float, float]:
    """(eps_r, eps_t) from the tightened numbers (``tube.TightenedSets`` or the NMPC's copy).

    ``weights`` may override the airframe gains' h/k values (the NMPC's MpcWeights).
    """
    del wrench_set, tube_radii  # already inside the tightened numbers
    g = airframe.gains
    if weights is not None:
        import dataclasses

        names = ("k6", "k7", "k8", "k9", "h11", "h21", "h22", "q11", "q12", "q21", "q22", "r1", "r2")
        over = {k: getattr(weights, k) for k in names if hasattr(weights, k)}
        g = dataclasses.replace(g, **over)
    # The terminal laws do not hold the tilt band, so the whole band (not the
    # nominal's tightened one) bounds the gravity part of F_bar.
    lo, hi = airframe.limits.tilt_cos_min, airframe.limits.tilt_cos_max
    eps_r = rotational_level(
        np.asarray(model.M_t_kg_m2), g, float(tight.tau_bar_m_Nm), float(tight.omega_bar_max_rad_s)
    )
    eps_t = translational_level(
        model.m_t_kg, model.gravity_m_s2, g, float(tight.F_bar_m_h_N), float(tight.F_bar_m_z_N),
        float(tight.F_z_centre_N), float(lo), float(hi),
    )
    return eps_r, eps_t

"""Lipschitz constants L1 (36) and L3 (39) of the gyroscopic terms.

``eta2(w) = w x (M w)`` and ``eta1(w) = M^{-1} eta2(w)`` on the ball
``|w| <= w_m``. Both Jacobians are linear in ``w``:
``D eta2(w) = hat(w) M - hat(M w)``, ``D eta1(w) = M^{-1} D eta2(w)``, so
the spectral norm of the Jacobian is convex in ``w`` and its maximum over the
ball is attained on the sphere, where by homogeneity it equals ``w_m`` times
the maximum over unit vectors. On a convex set, the Lipschitz constant is the
supremum of the Jacobian norm (mean-value theorem), hence
``L = w_m max_{|u|=1} |D eta(u)|_2``.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize

FloatArray = NDArray[np.float64]

# Unit directions sampled before local refinement (seeded, deterministic).
N_SAMPLES = 4000
SAMPLE_SEED = 11
N_REFINE = 4
_CACHE: dict[tuple[bytes, bool], float] = {}


def _jacobians(U: FloatArray, M: FloatArray, Minv: FloatArray | None) -> FloatArray:
    """D eta(u) for rows of U (m, 3) -> (m, 3, 3)."""
    def hat_rows(V: FloatArray) -> FloatArray:
        z = np.zeros(V.shape[0])
        return np.stack(
            [np.stack([z, -V[:, 2], V[:, 1]], -1), np.stack([V[:, 2], z, -V[:, 0]], -1), np.stack([-V[:, 1], V[:, 0], z], -1)],
            axis=1,
        )

    J = hat_rows(U) @ M - hat_rows(U @ M.T)
    return J if Minv is None else Minv @ J


def _max_jacobian_norm(M: FloatArray, Minv: FloatArray | None) -> float:
    key = (np.ascontiguousarray(M).tobytes(), Minv is None)
    if key not in _CACHE:
        _CACHE[key] = _max_jacobian_norm_uncached(M, Minv)
    return _CACHE[key]


def _max_jacobian_norm_uncached(M: FloatArray, Minv: FloatArray | None) -> float:
    rng = np.random.default_rng(SAMPLE_SEED)
    U = rng.normal(size=(N_SAMPLES, 3))
    U /= np.linalg.norm(U, axis=1, keepdims=True)
    norms = np.linalg.norm(_jacobians(U, M, Minv), ord=2, axis=(1, 2))

    def neg(u: FloatArray) -> float:
        u = u / max(np.linalg.norm(u), 1e-300)
        return -float(np.linalg.norm(_jacobians(u[None, :], M, Minv)[0], ord=2))

    best = float(norms.max())
    for idx in np.argsort(-norms)[:N_REFINE]:
        best = max(best, -minimize(neg, U[idx], method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-12}).fun)
    return best


def lipschitz_L1(M_t_kg_m2: ArrayLike, omega_m_rad_s: float) -> float:
    """L1 of ``eta1(w) = M^{-1} (w x M w)`` on ``|w| <= omega_m`` (36) [1/s]."""
    M = np.asarray(M_t_kg_m2, dtype=float)
    return omega_m_rad_s * _max_jacobian_norm(M, np.linalg.inv(M))


def lipschitz_L3(M_t_kg_m2: ArrayLike, omega_m_rad_s: float) -> float:
    """L3 of ``eta2(w) = w x M w`` on ``|w| <= omega_m`` (39) [kg m^2/s]."""
    return omega_m_rad_s * _max_jacobian_norm(np.asarray(M_t_kg_m2, dtype=float), None)


def eta1(omega: ArrayLike, M_t_kg_m2: ArrayLike) -> FloatArray:
    """``M^{-1} (w x M w)`` [rad/s^2]."""
    M = np.asarray(M_t_kg_m2, dtype=float)
    w = np.asarray(omega, dtype=float)
    return np.linalg.solve(M, np.cross(w, M @ w))


def eta2(omega: ArrayLike, M_t_kg_m2: ArrayLike) -> FloatArray:
    """``w x M w`` [N m]."""
    M = np.asarray(M_t_kg_m2, dtype=float)
    w = np.asarray(omega, dtype=float)
    return np.cross(w, M @ w)

"""Admissible wrench set U_w = S5 x S7 of Lemma 1, (14)-(17), and how we pick it.

Set definitions (all in the system COM frame {F_c}, z down)
-----------------------------------------------------------
``S5 = {F : F_x^2 + F_y^2 <= F_m_h^2, |F_z + F_z_centre| <= F_m_z}``
``S7 = {tau : |tau| <= tau_m}``

The paper fixes ``F_z_centre = m_t g``; we keep it as an explicit parameter
(``F_z_centre_N``) because Lemma 1 only proves that *some* product of
cylinders lies inside the feasible wrench set, and the member centred on the
gravity force cannot hold the load in the paper's tilt band (PAPER-NOTES 2).
For NMPC constraints use :meth:`WrenchSet.constraint_values`.

Containment proof used here
---------------------------
Let ``W = B(U_T x ... x U_T)`` be the wrenches reachable by allocation.
``U_T = {Y : |Y| <= T_m, angle(Y, -e3) <= acos L_c}`` is convex (cone ∩ ball),
so W is convex and ``U_w ⊆ W`` iff the support functions satisfy
``h_W(c) >= h_Uw(c)`` for every direction ``c`` in R^6, where
``h_W(c) = sum_i h_UT(B_i^T c)`` and ``h_UT(d) = T_m |d| cos(max(0, phi - alpha))``
for ``phi = angle(d, -e3) < alpha + pi/2`` (else 0). Both sides are linear in
``tau_m``, so the largest admissible ``tau_m`` for given force cylinder is
``min_c (h_W(c) - h_S5(c_F)) / |c_tau|``, found by dense sampling of the unit
sphere in R^6 plus a vectorised local search, then shrunk by ``TAU_SAFETY``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mavts_controller.airframe import Airframe, SystemModel

FloatArray = NDArray[np.float64]

# Directions sampled on S^5 for the support-function search, and how many of
# the worst are refined locally. Seeded: the result is deterministic.
N_DIRECTIONS = 40000
N_REFINE = 24
DIRECTION_SEED = 5
# Local refinement (``_refine_minimum``): candidates per point and round,
# initial and final step on the sphere, maximum rounds.
REFINE_CANDIDATES = 64
REFINE_STEP0 = 0.05
REFINE_STEP_MIN = 1e-7
REFINE_ROUNDS = 400
# tau_m is taken this fraction of the computed supremum, to cover the
# residual error of the sampled minimisation.
TAU_SAFETY = 0.97


@dataclass(frozen=True)
class WrenchSet:
    """U_w = S5 x S7 (Lemma 1), with an explicit vertical centre.

    Attributes
    ----------
    F_m_h_N : horizontal radius of S5 [N].
    F_m_z_N : vertical half-height of S5 [N].
    tau_m_Nm : radius of S7 [N m].
    F_z_centre_N : S5 is centred at ``F = (0, 0, -F_z_centre_N)`` [N]
        (paper: ``m_t g``).
    """

    F_m_h_N: float
    F_m_z_N: float
    tau_m_Nm: float
    F_z_centre_N: float

    def __post_init__(self) -> None:
        for name in ("F_m_h_N", "F_m_z_N", "tau_m_Nm"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"WrenchSet.{name} must be finite and >= 0, got {v}")
        if not math.isfinite(self.F_z_centre_N):
            raise ValueError(f"WrenchSet.F_z_centre_N must be finite, got {self.F_z_centre_N}")

    def contains(self, F_N: ArrayLike, tau_Nm: ArrayLike, tol: float = 1e-9) -> bool:
        """True if ``(F, tau)`` lies in S5 x S7 (within ``tol`` [N, N m])."""
        F = np.asarray(F_N, dtype=float)
        tau = np.asarray(tau_Nm, dtype=float)
        return bool(
            math.hypot(F[0], F[1]) <= self.F_m_h_N + tol
            and abs(F[2] + self.F_z_centre_N) <= self.F_m_z_N + tol
            and float(np.linalg.norm(tau)) <= self.tau_m_Nm + tol
        )

    def constraint_values(self, F: Any, tau: Any) -> list[Any]:
        """Smooth constraint functions, all ``<= 0`` inside (numpy or CasADi).

        ``[F_x^2 + F_y^2 - F_m_h^2, (F_z + F_z_centre)^2 - F_m_z^2, tau^T tau - tau_m^2]``
        """
        return [
            F[0] * F[0] + F[1] * F[1] - self.F_m_h_N**2,
            (F[2] + self.F_z_centre_N) ** 2 - self.F_m_z_N**2,
            tau[0] * tau[0] + tau[1] * tau[1] + tau[2] * tau[2] - self.tau_m_Nm**2,
        ]

    def shrunk(self, force_N: float, torque_Nm: float) -> "WrenchSet":
        """Pontryagin difference with balls: ``S5 ⊖ B(force_N)`` x ``S7 ⊖ B(torque_Nm)`` (44)."""
        return WrenchSet(
            F_m_h_N=max(0.0, self.F_m_h_N - force_N),
            F_m_z_N=max(0.0, self.F_m_z_N - force_N),
            tau_m_Nm=max(0.0, self.tau_m_Nm - torque_Nm),
            F_z_centre_N=self.F_z_centre_N,
        )


def _thrust_set_support(D: FloatArray, max_thrust_N: float, cos_alpha: float) -> FloatArray:
    """h_UT(d) for rows of D (..., 3): support function of cone ∩ ball around -e3."""
    norm = np.linalg.norm(D, axis=-1)
    cos_phi = np.divide(-D[..., 2], norm, out=np.ones_like(norm), where=norm > 0)
    phi = np.arccos(np.clip(cos_phi, -1.0, 1.0))
    alpha = math.acos(cos_alpha)
    gap = np.maximum(phi - alpha, 0.0)
    return max_thrust_N * norm * np.where(gap < 0.5 * math.pi, np.cos(gap), 0.0)


def reachable_support(C: FloatArray, model: SystemModel, airframe: Airframe,
                      thrust_limits_N: FloatArray | None = None) -> FloatArray:
    """h_W(c) for directions C (m, 6): sum over vehicles of h_UT(B_i^T c).

    ``thrust_limits_N`` (n,) replaces T_m per vehicle (a failed vehicle: 0, half thrust: T_m/2);
    None means T_m for all.
    """
    D = (C @ model.B).reshape(C.shape[0], model.n, 3)
    limits = airframe.vehicle.max_thrust_N if thrust_limits_N is None else thrust_limits_N
    return _thrust_set_support(D, limits, airframe.joint_cos_min).sum(axis=1)


def vehicle_thrust_limits(airframe: Airframe, thrust_limits_N: ArrayLike | None) -> FloatArray | None:
    """Checked (n,) per-vehicle thrust limits in [0, T_m] [N], or None (all T_m)."""
    if thrust_limits_N is None:
        return None
    limits = np.asarray(thrust_limits_N, dtype=float).reshape(-1)
    T_m = airframe.vehicle.max_thrust_N
    if limits.shape != (airframe.n,) or not np.all(np.isfinite(limits)) or np.any(limits < 0.0) \
            or np.any(limits > T_m):
        raise ValueError(f"thrust_limits_N must be {airframe.n} values in [0, T_m = {T_m:.4g}] N, "
                         f"got {limits.tolist()}")
    limits.setflags(write=False)
    return limits


def _force_support(C: FloatArray, F_m_h: float, F_m_z: float, F_z_centre: float) -> FloatArray:
    return F_m_h * np.hypot(C[:, 0], C[:, 1]) + F_m_z * np.abs(C[:, 2]) - F_z_centre * C[:, 2]


_TAU_CACHE: dict[tuple, float] = {}


def max_torque_radius(
    model: SystemModel, airframe: Airframe, F_m_h_N: float, F_m_z_N: float, F_z_centre_N: float,
    thrust_limits_N: FloatArray | None = None,
) -> float:
    """Cached :func:`_max_torque_radius` (about 1 s per evaluation)."""
    key = (model.B.tobytes(), airframe.vehicle.max_thrust_N, airframe.joint_cos_min, F_m_h_N, F_m_z_N, F_z_centre_N,
           None if thrust_limits_N is None else np.asarray(thrust_limits_N, float).tobytes())
    if key not in _TAU_CACHE:
        _TAU_CACHE[key] = _max_torque_radius(model, airframe, F_m_h_N, F_m_z_N, F_z_centre_N, thrust_limits_N)
    return _TAU_CACHE[key]


def _refine_minimum(fn: Callable[[FloatArray], FloatArray], starts: FloatArray, rng: np.random.Generator) -> float:
    """Vectorised local random search on the unit sphere: min of fn near each start.

    Each round perturbs every current point by ``REFINE_CANDIDATES`` random
    steps of the current size, keeps improvements, and halves the step when a
    round brings none; ``fn`` maps (m, 6) unit directions to (m,) values.
    """
    X = starts / np.linalg.norm(starts, axis=1, keepdims=True)
    best = fn(X)
    step = np.full(X.shape[0], REFINE_STEP0)
    for _ in range(REFINE_ROUNDS):
        cand = X[:, None, :] + step[:, None, None] * rng.normal(size=(X.shape[0], REFINE_CANDIDATES, 6))
        cand /= np.linalg.norm(cand, axis=2, keepdims=True)
        vals = fn(cand.reshape(-1, 6)).reshape(X.shape[0], REFINE_CANDIDATES)
        j = np.argmin(vals, axis=1)
        v = vals[np.arange(X.shape[0]), j]
        better = v < best
        X[better] = cand[better, j[better]]
        best[better] = v[better]
        step[~better] *= 0.5
        if np.all(step < REFINE_STEP_MIN):
            break
    return float(best.min())


def _max_torque_radius(
    model: SystemModel, airframe: Airframe, F_m_h_N: float, F_m_z_N: float, F_z_centre_N: float,
    thrust_limits_N: FloatArray | None = None,
) -> float:
    """Supremum of tau_m with S5(F_m_h, F_m_z, centre) x S7(tau_m) ⊆ W [N m]."""
    rng = np.random.default_rng(DIRECTION_SEED)
    C = rng.normal(size=(N_DIRECTIONS, 6))
    # Pure-force directions decide whether S5 alone fits; include them densely.
    n_force = N_DIRECTIONS // 4
    C[:n_force, 3:] = 0.0
    C /= np.linalg.norm(C, axis=1, keepdims=True)

    def force_margin(D: FloatArray) -> FloatArray:
        D = np.concatenate([D[:, :3], np.zeros((D.shape[0], 3))], axis=1)
        D /= np.linalg.norm(D, axis=1, keepdims=True)
        return reachable_support(D, model, airframe, thrust_limits_N) - _force_support(D, F_m_h_N, F_m_z_N,
                                                                                        F_z_centre_N)

    def ratio(D: FloatArray) -> FloatArray:
        tn = np.linalg.norm(D[:, 3:], axis=1)
        m = reachable_support(D, model, airframe, thrust_limits_N) - _force_support(D, F_m_h_N, F_m_z_N,
                                                                                     F_z_centre_N)
        return np.where(tn > 1e-9, m / np.maximum(tn, 1e-9), np.inf)

    fm = force_margin(C[:n_force])
    min_force_margin = min(float(fm.min()), _refine_minimum(force_margin, C[np.argsort(fm)[:N_REFINE]], rng))
    if min_force_margin < 0.0:
        raise ValueError(
            f"force cylinder F_m_h={F_m_h_N:.3f} N, F_m_z={F_m_z_N:.3f} N, centre={F_z_centre_N:.3f} N is not "
            f"reachable inside U_T (support margin {min_force_margin:.3g} N, bound >= 0); reduce force_margin_N"
        )
    r = ratio(C[n_force:])
    best = min(float(r.min()), _refine_minimum(ratio, C[n_force:][np.argsort(r)[:N_REFINE]], rng))
    return max(0.0, best)


def admissible_wrench_set(model: SystemModel, airframe: Airframe,
                          thrust_limits_N: ArrayLike | None = None) -> WrenchSet:
    """Our member of Lemma 1's family for this airframe (``airframe.wrench_set``).

    ``thrust_limits_N`` (n,) gives each vehicle its own T_m (a failed vehicle 0, half thrust T_m/2):
    the same force cylinder, and the torque radius the remaining thrust sets can add to it
    (Lemma 1 for the remaining vehicles; ValueError when the cylinder itself is out of reach).

    Notes
    -----
    Inputs: hover tilt band ``[c_lo, c_hi]`` (cosines), a force margin ``m_F``,
    a centre rule. The hover force in the body frame is
    ``F_h = -m_t g R0^T e3``: lateral ``m_t g sin(theta)``, vertical
    ``-m_t g cos(theta)``. We take

    * ``F_m_h = m_t g sqrt(1 - c_lo^2) + m_F``
    * centre ``hover_band``: ``F_z_centre = m_t g (c_lo + c_hi)/2``,
      ``F_m_z = m_t g (c_hi - c_lo)/2 + m_F``;
      centre ``gravity`` (paper): ``F_z_centre = m_t g``, ``F_m_z = m_t g (1 - c_lo) + m_F``
    * ``tau_m = TAU_SAFETY * max_torque_radius(...)``.

    So every hover wrench of the band, grown by ``m_F`` in every force
    direction, is in S5, and U_w ⊆ W by the support-function test.
    """
    d = airframe.wrench_set
    mg = model.weight_N
    F_m_h = mg * math.sqrt(1.0 - d.hover_tilt_cos_min**2) + d.force_margin_N
    if d.centre == "hover_band":
        centre = mg * 0.5 * (d.hover_tilt_cos_min + d.hover_tilt_cos_max)
        F_m_z = mg * 0.5 * (d.hover_tilt_cos_max - d.hover_tilt_cos_min) + d.force_margin_N
    else:
        centre = mg
        F_m_z = mg * (1.0 - d.hover_tilt_cos_min) + d.force_margin_N
    tau_sup = max_torque_radius(model, airframe, F_m_h, F_m_z, centre, vehicle_thrust_limits(airframe, thrust_limits_N))
    return WrenchSet(F_m_h_N=F_m_h, F_m_z_N=F_m_z, tau_m_Nm=TAU_SAFETY * tau_sup, F_z_centre_N=centre)


def paper_wrench_set(model: SystemModel) -> WrenchSet:
    """The paper's literal U_w for ``paper_6quad`` (sec. 5.1.1): 35 N, 42 N, 15.2 N m, centre m_t g."""
    return WrenchSet(F_m_h_N=35.0, F_m_z_N=42.0, tau_m_Nm=15.2, F_z_centre_N=model.weight_N)

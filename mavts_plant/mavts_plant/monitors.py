"""Constraint monitors of the plant: tilt band, joint range (14), thrust limit, load rate, obstacle clearance.

All functions are vectorised over time (leading axis) so the simulator evaluates
them once over a whole run; :class:`ConstraintMonitor` wraps them for one sample
(the plant node publishes its margins). A margin is "distance to the bound":
>= 0 means fulfilled, < 0 violated, in the unit of the monitored quantity.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

E3 = np.array([0.0, 0.0, 1.0])
CONSTRAINT_NAMES = ("load_tilt", "joint_range", "thrust", "angular_rate")


def tilt_cos(R0: np.ndarray) -> np.ndarray:
    """e3^T R0 e3 for rotations of shape (..., 3, 3): the cosine of the load's tilt."""
    return np.asarray(R0)[..., 2, 2]


def joint_cos(R0: np.ndarray, R_vehicles: np.ndarray) -> np.ndarray:
    """e3^T R0^T R_i e3 (14) for R0 (T, 3, 3) and R_i (T, n, 3, 3); returns (T, n)."""
    z_load = np.asarray(R0)[..., :, 2]  # R0 e3 in {E}
    z_veh = np.asarray(R_vehicles)[..., :, 2]  # R_i e3 in {E}
    return np.einsum("tj,tij->ti", z_load, z_veh)


def obstacle_clearance_m(position_m: np.ndarray, centres_m: np.ndarray, radii_m: np.ndarray) -> np.ndarray:
    """Distance of the system COM to each obstacle surface [m], (T, k); negative inside."""
    p = np.asarray(position_m)[:, None, :]
    return np.linalg.norm(p - np.asarray(centres_m)[None, :, :], axis=2) - np.asarray(radii_m)[None, :]


@dataclass(frozen=True)
class ConstraintLimits:
    """Bounds monitored: tilt band [lo, hi], L_c, T_m [N], ||omega0|| max [rad/s]."""

    tilt_cos_lo: float
    tilt_cos_hi: float
    joint_cos_min: float
    max_thrust_N: float
    angular_rate_max_rad_s: float

    def __post_init__(self) -> None:
        if not 0.0 <= self.tilt_cos_lo <= self.tilt_cos_hi <= 1.0:
            raise ValueError(f"tilt band [{self.tilt_cos_lo}, {self.tilt_cos_hi}] must satisfy 0 <= lo <= hi <= 1")
        if not 0.0 < self.joint_cos_min < 1.0:
            raise ValueError(f"joint_cos_min = {self.joint_cos_min} must be in (0, 1)")
        if not self.max_thrust_N > 0.0:
            raise ValueError(f"max_thrust_N = {self.max_thrust_N} must be > 0")
        if not self.angular_rate_max_rad_s > 0.0:
            raise ValueError(f"angular_rate_max_rad_s = {self.angular_rate_max_rad_s} must be > 0")


def constraint_margins(limits: ConstraintLimits, R0: np.ndarray, R_vehicles: np.ndarray, omega0_rad_s: np.ndarray,
                       thrust_cmd_N: np.ndarray, thrust_actual_N: np.ndarray) -> dict[str, np.ndarray]:
    """Margin time series (T,) per constraint (worst over vehicles where per-vehicle).

    Thrust uses the larger of commanded and actual thrust: the rotors cannot exceed
    T_m physically, so a violation shows up as a command the allocation should not
    have produced.
    """
    tilt = tilt_cos(R0)
    jc = joint_cos(R0, R_vehicles)
    thrust = np.maximum(np.asarray(thrust_cmd_N), np.asarray(thrust_actual_N))
    return {
        "load_tilt": np.minimum(tilt - limits.tilt_cos_lo, limits.tilt_cos_hi - tilt),
        "joint_range": jc.min(axis=1) - limits.joint_cos_min,
        "thrust": limits.max_thrust_N - thrust.max(axis=1),
        "angular_rate": limits.angular_rate_max_rad_s - np.linalg.norm(omega0_rad_s, axis=1),
    }


class ConstraintMonitor:
    """Margins of one sample (for the plant node's status)."""

    def __init__(self, limits: ConstraintLimits) -> None:
        self.limits = limits

    def margins(self, R0: np.ndarray, R_vehicles: np.ndarray, omega0_rad_s: np.ndarray,
                thrust_cmd_N: np.ndarray, thrust_actual_N: np.ndarray) -> dict[str, float]:
        series = constraint_margins(self.limits, np.asarray(R0)[None], np.asarray(R_vehicles)[None],
                                    np.asarray(omega0_rad_s)[None], np.asarray(thrust_cmd_N)[None],
                                    np.asarray(thrust_actual_N)[None])
        return {k: float(v[0]) for k, v in series.items()}


def wrench_outside(margins: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distances of u_0,d from U_w = S5 x S7 given its margins (T, 3) (horizontal, vertical [N], torque [N m]).

    S5 is a cylinder: outside it by ``-m_h`` radially and ``-m_z`` axially, the distance is
    ``hypot(max(0, -m_h), max(0, -m_z))`` [N]; S7 is a ball: ``max(0, -m_tau)`` [N m]. Rows with
    a NaN margin (no tube-MPC diagnostics) give NaN.
    """
    margins = np.asarray(margins, dtype=float).reshape(-1, 3)
    out = np.maximum(-margins, 0.0)
    force, torque = np.hypot(out[:, 0], out[:, 1]), out[:, 2].copy()
    missing = ~np.all(np.isfinite(margins), axis=1)
    force[missing], torque[missing] = np.nan, np.nan
    return force, torque

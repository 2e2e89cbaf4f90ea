"""Bounded random disturbances d ~ U(-b, b) per component (Section 5.1.1; PAPER-NOTES 8).

Read as accelerations added to the equations of motion: d_{0,t} [m/s^2; {E}] in (6)
(translation of the system COM), d_{0,r} [rad/s^2; {F_l}] in (6) (rotation),
d_{i,r} [rad/s^2; {O_i}] in (11) for each vehicle, and optionally d_{i,t}
[m/s^2; {O_i}] in (2a), which acts on the joint of vehicle i as the force
m_i R_i d_{i,t}. Each draw is held (zero-order hold) for ``redraw_period_s``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Default hold time of one draw [s]: the controller period of the paper set-up, so
# each feedback tick sees a fresh draw and the plant sees a piecewise-constant input.
DEFAULT_REDRAW_PERIOD_S = 0.01


@dataclass(frozen=True)
class DisturbanceBounds:
    """Per-component bounds b of U(-b, b) (all >= 0; 0 disables that channel).

    Attributes
    ----------
    vehicle_rad_s2 : float
        Vehicle angular acceleration d_{i,r} [rad/s^2; {O_i}].
    load_m_s2 : float
        System translational acceleration d_{0,t} [m/s^2; {E}].
    load_rad_s2 : float
        Load angular acceleration d_{0,r} [rad/s^2; {F_l}].
    vehicle_m_s2 : float
        Vehicle translational acceleration d_{i,t} [m/s^2; {O_i}] (not in the paper's list; default 0).
    redraw_period_s : float
        Hold time of one draw [s].
    """

    vehicle_rad_s2: float = 1.0
    load_m_s2: float = 1.0
    load_rad_s2: float = 1.0
    vehicle_m_s2: float = 0.0
    redraw_period_s: float = DEFAULT_REDRAW_PERIOD_S

    def __post_init__(self) -> None:
        for name in ("vehicle_rad_s2", "load_m_s2", "load_rad_s2", "vehicle_m_s2"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"disturbance.{name} = {value} must be finite and >= 0")
        if not (np.isfinite(self.redraw_period_s) and self.redraw_period_s > 0.0):
            raise ValueError(f"disturbance.redraw_period_s = {self.redraw_period_s} must be > 0")


@dataclass(frozen=True)
class DisturbanceSample:
    """One draw. Shapes: load_* (3,), vehicle_* (n, 3)."""

    load_accel_m_s2: np.ndarray
    load_ang_accel_rad_s2: np.ndarray
    vehicle_ang_accel_rad_s2: np.ndarray
    vehicle_accel_m_s2: np.ndarray

    def as_vector(self) -> np.ndarray:
        """Flat layout used by the compiled plant: load (3), load rot (3), vehicles rot (3n), vehicles trans (3n)."""
        return np.concatenate([self.load_accel_m_s2, self.load_ang_accel_rad_s2,
                               self.vehicle_ang_accel_rad_s2.reshape(-1), self.vehicle_accel_m_s2.reshape(-1)])

    @staticmethod
    def from_vector(vector: np.ndarray, n: int) -> "DisturbanceSample":
        """Inverse of :meth:`as_vector` for ``n`` vehicles (the fields are views of ``vector``)."""
        return DisturbanceSample(load_accel_m_s2=vector[0:3], load_ang_accel_rad_s2=vector[3:6],
                                 vehicle_ang_accel_rad_s2=vector[6:6 + 3 * n].reshape(n, 3),
                                 vehicle_accel_m_s2=vector[6 + 3 * n:6 + 6 * n].reshape(n, 3))


def disturbance_vector_size(n: int) -> int:
    return 6 + 6 * n


class DisturbanceGenerator:
    """Seeded generator of held uniform draws (numpy ``default_rng(seed)``)."""

    def __init__(self, bounds: DisturbanceBounds, n_vehicles: int, seed: int) -> None:
        if n_vehicles < 1:
            raise ValueError(f"n_vehicles = {n_vehicles} must be >= 1")
        self.bounds = bounds
        self.n = n_vehicles
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)
        b, n = bounds, n_vehicles
        # bound of each entry of the flat layout of DisturbanceSample.as_vector
        self._scale = np.concatenate([np.full(3, b.load_m_s2), np.full(3, b.load_rad_s2),
                                      np.full(3 * n, b.vehicle_rad_s2), np.full(3 * n, b.vehicle_m_s2)])
        self._next_draw_s = -np.inf
        self._current: DisturbanceSample | None = None

    def draw(self) -> DisturbanceSample:
        """A fresh independent draw."""
        # One call for all channels: the generator fills it from the same stream in the same
        # order as one call per channel (load, load rot, vehicles rot, vehicles trans) would.
        draws = self._rng.uniform(-1.0, 1.0, disturbance_vector_size(self.n)) * self._scale
        return DisturbanceSample.from_vector(draws, self.n)

    def at(self, t_s: float) -> DisturbanceSample:
        """The draw in force at time ``t_s`` (times must not decrease)."""
        # Half a microsecond of slack so t = k * period lands on the new draw despite round-off.
        if self._current is None or t_s >= self._next_draw_s - 5e-7:
            self._current = self.draw()
            start = 0.0 if self._next_draw_s == -np.inf else self._next_draw_s
            self._next_draw_s = start + self.bounds.redraw_period_s
            while self._next_draw_s <= t_s + 5e-7:
                self._next_draw_s += self.bounds.redraw_period_s
        return self._current

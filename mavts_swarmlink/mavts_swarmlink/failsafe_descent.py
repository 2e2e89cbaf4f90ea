"""The vehicle-side failsafe descent: what each vehicle does on its own when the load computer goes quiet.

Without valid setpoints a vehicle knows only what its own flight controller knows: its attitude, its
vertical velocity (a PX4 has it from its EKF) and the thrust it was told to give while things were well. The
descent uses exactly that, with no knowledge of the load or of the other vehicles:

* attitude level at the last yaw (zero body rate), so the joint forces stay vertical and no vehicle pulls
  the load sideways;
* thrust ``T = T_hover (1 - a / g)`` with ``a = clip(k_v (v_ref - v_z), ±a_max)`` (z down: ``a > 0`` is
  "accelerate downwards"), where ``T_hover`` is the vehicle's hover-share estimate, a low-pass of the lifting
  part ``T e3'R e3`` of the valid setpoints (:class:`HoverShare`): levelled, that thrust lifts what the
  vehicle lifted before; each vehicle closes its own vertical-velocity loop, so a vehicle
  that sinks faster than the others gives more thrust and the load stays level;
* ``v_ref = v_profile + k_z (z_profile - z)``: the vehicle's own height profile from where it entered the
  failsafe, level for ``hold_s`` (a short outage is ridden through at constant height), then down with
  ``v_profile = descent_rate (1 - exp(-k_v t))``, the velocity loop's own response, so a vehicle that follows
  its loop is on its profile and the rate does not overshoot; following its own height, each corner of the load keeps its height relative to the others,
  so the load keeps the tilt it had (without a height estimate the term is left out);
* once descending and slower than ``landed_speed`` for ``landed_s`` the vehicle is on the ground: thrust 0.

Pure: times come from the caller.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from mavts_swarmlink.protocol import (FAILSAFE_ACCEL_LIMIT_M_S2, FAILSAFE_DESCENT_RATE_M_S, FAILSAFE_HEIGHT_GAIN_1_S,
                                      FAILSAFE_HOLD_S, FAILSAFE_LANDED_S, FAILSAFE_LANDED_SPEED_M_S,
                                      FAILSAFE_VELOCITY_GAIN_1_S, GRAVITY_M_S2, HOVER_SHARE_TIME_CONSTANT_S)


class DescentPhase(enum.Enum):
    HOLD = "hold"          # level, v_ref = 0
    DESCENT = "descent"    # level, v_ref = descent rate
    LANDED = "landed"      # on the ground: thrust off


@dataclass(frozen=True)
class DescentConfig:
    """Parameters of the failsafe descent (SI; z down)."""

    hold_s: float = FAILSAFE_HOLD_S
    descent_rate_m_s: float = FAILSAFE_DESCENT_RATE_M_S
    velocity_gain_1_s: float = FAILSAFE_VELOCITY_GAIN_1_S
    height_gain_1_s: float = FAILSAFE_HEIGHT_GAIN_1_S
    accel_limit_m_s2: float = FAILSAFE_ACCEL_LIMIT_M_S2
    hover_time_constant_s: float = HOVER_SHARE_TIME_CONSTANT_S
    landed_speed_m_s: float = FAILSAFE_LANDED_SPEED_M_S
    landed_s: float = FAILSAFE_LANDED_S
    gravity_m_s2: float = GRAVITY_M_S2

    def __post_init__(self) -> None:
        for name in ("descent_rate_m_s", "velocity_gain_1_s", "height_gain_1_s", "accel_limit_m_s2", "hover_time_constant_s",
                     "landed_speed_m_s", "landed_s", "gravity_m_s2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} = {value!r} must be positive and finite")
        if not (math.isfinite(self.hold_s) and self.hold_s >= 0.0):
            raise ValueError(f"hold_s = {self.hold_s!r} must be >= 0 [s]")
        if self.accel_limit_m_s2 >= self.gravity_m_s2:
            raise ValueError(f"accel_limit_m_s2 = {self.accel_limit_m_s2} must be below g = {self.gravity_m_s2}")
        if self.landed_speed_m_s >= self.descent_rate_m_s:
            raise ValueError(f"landed_speed_m_s = {self.landed_speed_m_s} must be below the descent rate "
                             f"{self.descent_rate_m_s} m/s")


class HoverShare:
    """The vehicle's estimate of its share of the hover thrust [N]: a first-order low-pass of valid setpoints."""

    def __init__(self, time_constant_s: float) -> None:
        self.time_constant_s = time_constant_s
        self.thrust_n: float | None = None
        self._time_s: float | None = None

    def update(self, thrust_n: float, now_s: float) -> None:
        if self.thrust_n is None or self._time_s is None:
            self.thrust_n = thrust_n
        else:
            dt_s = max(0.0, now_s - self._time_s)
            self.thrust_n += (thrust_n - self.thrust_n) * dt_s / (self.time_constant_s + dt_s)
        self._time_s = now_s


class FailsafeDescent:
    """Phase and thrust of the failsafe since :meth:`start`."""

    def __init__(self, config: DescentConfig = DescentConfig()) -> None:
        self.config = config
        self.started_s: float | None = None
        self.phase = DescentPhase.HOLD
        self._slow_since_s: float | None = None
        self.start_z_m: float | None = None

    def start(self, now_s: float) -> None:
        self.started_s, self.phase, self._slow_since_s, self.start_z_m = now_s, DescentPhase.HOLD, None, None

    def thrust_n(self, hover_n: float, vertical_velocity_m_s: float, now_s: float, max_thrust_n: float,
                 height_z_m: float | None = None) -> float:
        """Thrust [N] at ``now_s`` from the hover share, the vertical velocity [m/s; {E}, z down] and, when
        known, the height z [m; {E}, z down]."""
        c = self.config
        elapsed_s = 0.0 if self.started_s is None else now_s - self.started_s
        if self.phase == DescentPhase.HOLD and elapsed_s >= c.hold_s:
            self.phase = DescentPhase.DESCENT
        if self.phase == DescentPhase.DESCENT:
            slow = abs(vertical_velocity_m_s) < c.landed_speed_m_s and elapsed_s >= c.hold_s + c.landed_s
            self._slow_since_s = (self._slow_since_s if self._slow_since_s is not None else now_s) if slow else None
            if self._slow_since_s is not None and now_s - self._slow_since_s >= c.landed_s:
                self.phase = DescentPhase.LANDED
        if self.phase == DescentPhase.LANDED:
            return 0.0
        descending_s = max(0.0, elapsed_s - c.hold_s)
        lag = math.exp(-c.velocity_gain_1_s * descending_s)
        v_ref = c.descent_rate_m_s * (1.0 - lag)
        if height_z_m is not None:
            if self.start_z_m is None:
                self.start_z_m = height_z_m
            profile_z_m = self.start_z_m + c.descent_rate_m_s * (descending_s - (1.0 - lag) / c.velocity_gain_1_s)
            v_ref += c.height_gain_1_s * (profile_z_m - height_z_m)
        accel = min(c.accel_limit_m_s2, max(-c.accel_limit_m_s2, c.velocity_gain_1_s * (v_ref - vertical_velocity_m_s)))
        return min(max_thrust_n, max(0.0, hover_n * (1.0 - accel / c.gravity_m_s2)))


def _rotate(q_wxyz: tuple[float, float, float, float], v: tuple[float, float, float]) -> tuple[float, float, float]:
    """R(q) v for a unit quaternion (w, x, y, z)."""
    w, x, y, z = q_wxyz
    vx, vy, vz = v
    # v + 2 w (u × v) + 2 u × (u × v), u = (x, y, z)
    cx, cy, cz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
    return (vx + 2.0 * (w * cx + y * cz - z * cy), vy + 2.0 * (w * cy + z * cx - x * cz),
            vz + 2.0 * (w * cz + x * cy - y * cx))


def attachment_height(com_z_m: float, load_q_wxyz: tuple[float, float, float, float],
                      com_to_load_m: tuple[float, float, float], attachment_m: tuple[float, float, float]) -> float:
    """Height z [m; {E}, z down] of a point of the rigid load (see :func:`attachment_vertical_velocity`)."""
    return com_z_m + com_to_load_m[2] + _rotate(load_q_wxyz, attachment_m)[2]


def attachment_vertical_velocity(load_q_wxyz: tuple[float, float, float, float],
                                 com_velocity_m_s: tuple[float, float, float],
                                 angular_velocity_rad_s: tuple[float, float, float],
                                 com_to_load_m: tuple[float, float, float],
                                 attachment_m: tuple[float, float, float]) -> float:
    """Vertical velocity [m/s; {E}, z down] of a point of the rigid load, as that vehicle's EKF would have it.

    Parameters
    ----------
    load_q_wxyz : load attitude R0 ({F_l} -> {E}).
    com_velocity_m_s : v0, velocity of the system COM [m/s; {E}].
    angular_velocity_rad_s : ω0 [rad/s; {F_l}].
    com_to_load_m : load COM minus system COM [m; {E}].
    attachment_m : the joint (the vehicle's COM) from the load COM [m; {F_l}].
    """
    omega = _rotate(load_q_wxyz, angular_velocity_rad_s)
    arm = _rotate(load_q_wxyz, attachment_m)
    r = tuple(a + b for a, b in zip(arm, com_to_load_m))
    return com_velocity_m_s[2] + omega[0] * r[1] - omega[1] * r[0]

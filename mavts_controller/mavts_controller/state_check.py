"""Plausibility check of the measured load state before the controller uses it.

A sample of the load's state (position, attitude, velocity, angular velocity and its sensor stamp) is
accepted only when

* every entry is finite;
* the attitude is a rotation (``max|RᵀR − I| ≤ ROTATION_TOLERANCE``, det > 0: the controller's own
  ``LoadState`` bound, so a sample this check passes is one the core accepts);
* its stamp is newer than the last accepted one (monotonic) and not older than ``max_age_s`` against
  the receiver's clock (fresh);
* it is consistent with the last accepted sample over the elapsed stamp time ``dt``: the position
  moved at most ``|v| dt + ½ a_max dt² + position_noise_m``, the attitude turned at most
  ``|ω| dt + ½ α_max dt² + attitude_noise_rad``, and the speed and the rate changed at most
  ``a_max dt + velocity_noise_m_s`` and ``α_max dt + rate_noise_rad_s``.

A rejected sample is not handed to the MPC or the feedback; its reason is counted. After
``max_consecutive_rejections`` rejections in a row the stream counts as lost (the controller stops
sending setpoints, so the vehicles' own failsafe takes over).

The check is ROS-free and works on plain arrays, because a sample with NaN or a non-rotation can
never be a :class:`~mavts_controller.state.LoadState` (whose constructor refuses it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mavts_controller.state import ROTATION_TOLERANCE

REASONS = ("non_finite", "not_rotation", "not_monotonic", "stale", "position_step", "attitude_step",
           "velocity_step", "rate_step")
"""Every reason a sample is rejected for, in the order they are tested."""


@dataclass(frozen=True)
class StateCheckLimits:
    """Thresholds of :class:`LoadStateCheck` (all > 0), with the reason for each default.

    Attributes
    ----------
    max_accel_m_s2 : bound a_max on the load's translational acceleration [m/s²]. 2 g: the vehicles
        lift at most 3 m_i g each and the load is heavier than the vehicles, so the system's
        acceleration stays below g beyond gravity; twice that leaves room for a bounded disturbance.
    max_angular_accel_rad_s2 : bound α_max on the load's angular acceleration [rad/s²]. 20: the
        admissible torque set (paper: τ_m = 15.2 N·m) over the smallest load inertia of the
        airframes (about 1 kg·m²) is below 16 rad/s², plus a disturbance of 1 rad/s².
    position_noise_m, attitude_noise_rad, velocity_noise_m_s, rate_noise_rad_s : what a sensor
        sample may scatter about the motion bound [m, rad, m/s, rad/s]: 0.05 m, 0.05 rad, 0.5 m/s,
        0.5 rad/s, ten times the noise of a motion-capture or RTK-aided estimate, and a tenth of
        the position step (10 m) and attitude flip (π) the fault table injects.
    max_age_s : a sample whose stamp is older than this on the receiver's clock is stale [s]. 0.1:
        the controller node's ``state_timeout_s``, after which it would declare the state lost anyway;
        a tighter bound rejected samples that a loaded 2-core machine delivered 50-60 ms late.
    max_consecutive_rejections : rejections in a row after which the stream counts as lost. 3:
        30 ms at 100 Hz, shorter than the vehicles' setpoint timeout, so the controller stops
        before a vehicle would act on a held command for long.
    """

    max_accel_m_s2: float = 19.62
    max_angular_accel_rad_s2: float = 20.0
    position_noise_m: float = 0.05
    attitude_noise_rad: float = 0.05
    velocity_noise_m_s: float = 0.5
    rate_noise_rad_s: float = 0.5
    max_age_s: float = 0.1
    max_consecutive_rejections: int = 3

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"state_check.{name} = {value} must be finite and > 0")


@dataclass(frozen=True)
class StateVerdict:
    """What the check said about one sample.

    Attributes
    ----------
    accepted : the sample may be used.
    reason : one of :data:`REASONS`, empty when accepted.
    detail : the value that failed and its bound, for a log line.
    consecutive_rejections : rejections in a row, this one included (0 when accepted).
    lost : ``consecutive_rejections`` reached ``max_consecutive_rejections``.
    """

    accepted: bool
    reason: str = ""
    detail: str = ""
    consecutive_rejections: int = 0
    lost: bool = False


@dataclass
class _Accepted:
    stamp_s: float
    position_m: np.ndarray
    rotation: np.ndarray
    velocity_m_s: np.ndarray
    angular_velocity_rad_s: np.ndarray


def _norm(a: np.ndarray) -> float:
    return math.sqrt(float(a.dot(a)))


def _rotation_angle_rad(R_a: np.ndarray, R_b: np.ndarray) -> float:
    cos = 0.5 * (float(np.sum(R_a * R_b)) - 1.0)  # trace(R_aᵀ R_b)
    return math.acos(min(1.0, max(-1.0, cos)))


@dataclass
class LoadStateCheck:
    """Stateful check of a stream of load-state samples (see the module docstring).

    Attributes
    ----------
    limits : the thresholds.
    rejected : rejected samples per reason since the start.
    accepted_count : samples accepted since the start.
    """

    limits: StateCheckLimits = field(default_factory=StateCheckLimits)
    rejected: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REASONS, 0))
    accepted_count: int = 0
    _last: _Accepted | None = None
    _in_row: int = 0

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    @property
    def consecutive_rejections(self) -> int:
        return self._in_row

    def reset(self) -> None:
        """Forget the last accepted sample: the next finite, rotation-valid, fresh one is accepted."""
        self._last = None
        self._in_row = 0

    def check(self, position_m: np.ndarray, rotation: np.ndarray, velocity_m_s: np.ndarray,
              angular_velocity_rad_s: np.ndarray, stamp_s: float, now_s: float) -> StateVerdict:
        """Judge one sample (arrays in the frames of ``LoadState``; stamp and receiver time [s], same clock)."""
        p = np.asarray(position_m, float).reshape(3)
        R = np.asarray(rotation, float).reshape(3, 3)
        v = np.asarray(velocity_m_s, float).reshape(3)
        w = np.asarray(angular_velocity_rad_s, float).reshape(3)
        reason, detail = self._judge(p, R, v, w, float(stamp_s), float(now_s))
        if not reason:
            self._last = _Accepted(float(stamp_s), p.copy(), R.copy(), v.copy(), w.copy())
            self._in_row = 0
            self.accepted_count += 1
            return StateVerdict(True)
        self.rejected[reason] += 1
        self._in_row += 1
        return StateVerdict(False, reason, detail, self._in_row,
                            self._in_row >= self.limits.max_consecutive_rejections)

    def _judge(self, p: np.ndarray, R: np.ndarray, v: np.ndarray, w: np.ndarray, stamp_s: float,
               now_s: float) -> tuple[str, str]:
        lim = self.limits
        if not (np.isfinite(p).all() and np.isfinite(R).all() and np.isfinite(v).all()
                and np.isfinite(w).all() and math.isfinite(stamp_s)):
            return "non_finite", "a position, attitude, velocity, rate or stamp entry is not finite"
        error = float(np.max(np.abs(R.T @ R - np.eye(3))))
        if error > ROTATION_TOLERANCE or np.linalg.det(R) <= 0.0:
            return "not_rotation", f"max|R^T R - I| = {error:.3g}, bound {ROTATION_TOLERANCE}, det > 0"
        last = self._last
        if last is not None and stamp_s <= last.stamp_s:
            return "not_monotonic", f"stamp {stamp_s:.6f} s, bound > {last.stamp_s:.6f} s (last accepted)"
        age = now_s - stamp_s
        if age > lim.max_age_s:
            return "stale", f"age {age:.3f} s, bound {lim.max_age_s} s"
        if last is None:
            return "", ""
        dt = stamp_s - last.stamp_s
        bound = _norm(last.velocity_m_s) * dt + 0.5 * lim.max_accel_m_s2 * dt * dt + lim.position_noise_m
        step = _norm(p - last.position_m)
        if step > bound:
            return "position_step", f"moved {step:.3f} m in {dt:.3f} s, bound {bound:.3f} m"
        bound = (_norm(last.angular_velocity_rad_s) * dt + 0.5 * lim.max_angular_accel_rad_s2 * dt * dt
                 + lim.attitude_noise_rad)
        step = _rotation_angle_rad(last.rotation, R)
        if step > bound:
            return "attitude_step", f"turned {step:.3f} rad in {dt:.3f} s, bound {bound:.3f} rad"
        bound = lim.max_accel_m_s2 * dt + lim.velocity_noise_m_s
        step = _norm(v - last.velocity_m_s)
        if step > bound:
            return "velocity_step", f"velocity changed {step:.3f} m/s in {dt:.3f} s, bound {bound:.3f} m/s"
        bound = lim.max_angular_accel_rad_s2 * dt + lim.rate_noise_rad_s
        step = _norm(w - last.angular_velocity_rad_s)
        if step > bound:
            return "rate_step", f"rate changed {step:.3f} rad/s in {dt:.3f} s, bound {bound:.3f} rad/s"
        return "", ""

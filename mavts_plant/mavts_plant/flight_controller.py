"""Each vehicle's flight controller (FC): attitude law (22)-(26), X mixer and rotor-speed saturation.

The FC runs at its own rate (default 500 Hz, like a PX4 attitude loop), samples its
vehicle's attitude and body rate, computes a body torque with the robust adaptive
law of the control core, adds the commanded thrust, mixes to four rotor thrusts,
clips them to the rotor-speed range and sends rotor-speed commands to the
actuators (:mod:`mavts_plant.actuator`).

Two implementations of the attitude law exist, selected by ``FlightControllerParams.law``:

* ``"compiled"`` (default): :func:`attitude_torque_sx`, the core's ``attitude_law``
  evaluated on CasADi SX and compiled into the plant step (fast; needed for the
  campaign's speed target). ``test/test_plant_core.py`` checks it against the core class.
* ``"core"``: the core class itself, called from Python once per vehicle and FC tick.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from mavts_plant.rotor import RotorParams

DEFAULT_FC_RATE_HZ = 500.0
FC_LAWS = ("compiled", "core")
# Projection bound of the adaptive estimate b_a^* (26) [rad/s^2]: 4x the per-vehicle
# disturbance bound sqrt(3) of the paper scenario (decision D5b).
DEFAULT_B_HAT_MAX_RAD_S2 = 4.0 * float(np.sqrt(3.0))


@dataclass(frozen=True)
class FlightControllerParams:
    """FC settings.

    Attributes
    ----------
    rate_hz : float
        FC loop rate [Hz]; its period must be a whole number of plant steps.
    law : str
        ``"compiled"`` or ``"core"`` (see the module docstring).
    b_hat_max_rad_s2 : float or None
        Projection bound of the adaptive estimate, b_a^* in [0, b_hat_max] (decision D5b
        in docs/plant_model.md: without it the estimate winds up while the rotors
        saturate); None = no bound (the core class as it is).
    """

    rate_hz: float = DEFAULT_FC_RATE_HZ
    law: str = "compiled"
    b_hat_max_rad_s2: float | None = DEFAULT_B_HAT_MAX_RAD_S2

    def __post_init__(self) -> None:
        if not (np.isfinite(self.rate_hz) and 10.0 <= self.rate_hz <= 10000.0):
            raise ValueError(f"fc rate_hz = {self.rate_hz} must be in [10, 10000] Hz")
        if self.law not in FC_LAWS:
            raise ValueError(f"fc law = {self.law!r} must be one of {FC_LAWS}")
        if self.b_hat_max_rad_s2 is not None and not (np.isfinite(self.b_hat_max_rad_s2)
                                                      and self.b_hat_max_rad_s2 > 0.0):
            raise ValueError(f"fc b_hat_max_rad_s2 = {self.b_hat_max_rad_s2} must be > 0 or None")


def attitude_torque_sx(R: ca.SX, w: ca.SX, R_cmd: ca.SX, w_cmd: ca.SX, a_cmd: ca.SX, b_hat: ca.SX,
                       inertia: np.ndarray, gains) -> tuple[ca.SX, ca.SX]:
    """Torque [N m; {O_i}] and d(b_hat)/dt of the core's adaptive law (22)-(26) on SX symbols.

    This evaluates ``mavts_controller.attitude_control.attitude_law`` itself with the
    CasADi backend, so the compiled FC and the core class run the very same expressions.
    ``gains`` is the airframe's ``AttitudeGains``.
    """
    from mavts_controller.array_ops import casadi_ops
    from mavts_controller.attitude_control import attitude_law

    out = attitude_law(R, w, R_cmd, w_cmd, a_cmd, b_hat, ca.DM(np.asarray(inertia, float)), gains, casadi_ops())
    return out.torque_Nm, out.b_a_hat_dot


# Yaw-column entries below this [N per N m] count as zero when fitting the yaw share.
_YAW_EPS = 1e-12


def _yaw_scale(f_base, f_yaw, f_min: float, f_max: float, where, fmin, fmax, one):
    """Largest s in [0, 1] with f_min <= f_base + s f_yaw <= f_max for every rotor (backend-neutral)."""
    s = one
    for j in range(4):
        up = (f_max - f_base[j]) / where(f_yaw[j] > _YAW_EPS, f_yaw[j], 1.0)
        down = (f_min - f_base[j]) / where(f_yaw[j] < -_YAW_EPS, f_yaw[j], -1.0)
        s_j = where(f_yaw[j] > _YAW_EPS, up, where(f_yaw[j] < -_YAW_EPS, down, 1.0))
        s = fmin(s, s_j)
    return fmax(fmin(s, 1.0), 0.0)


def _thrust_shift(f_base, f_min: float, f_max: float, fmin, fmax, reduce_max, reduce_min):
    """Common offset of all rotors that brings roll/pitch into range at the cost of thrust (PX4 style)."""
    hi, lo = reduce_max(f_base), reduce_min(f_base)
    return fmin(0.0, f_max - hi) + fmax(0.0, f_min - lo)


def mix_to_rotor_speed_sx(thrust_N: ca.SX, torque_Nm: ca.SX, rotor: RotorParams) -> ca.SX:
    """Rotor-speed commands [rad/s] for (T, tau) with priorities roll/pitch > thrust > yaw, then clipped.

    Notes
    -----
    Like the PX4 multirotor mixer: (1) f = A^{-1}[T; tau_x; tau_y; 0]; (2) if a rotor is
    out of [f_min, f_max], all four are shifted by a common offset (which changes only
    the thrust), so roll/pitch are met as long as their spread fits; (3) the yaw share
    s A^{-1}[0; 0; 0; tau_z] is added with the largest s in [0, 1] that keeps every
    rotor in range (the weak yaw axis, k_m/k_f = 8 mm, never eats roll/pitch
    authority); (4) each rotor is clipped. The commanded wrench is then not met:
    that is part of what the outer loop's tube has to absorb.
    """
    Minv = ca.DM(rotor.mixer_matrix())
    f_min = rotor.thrust_coeff_N_s2 * rotor.min_rotor_speed_rad_s ** 2
    f_max = rotor.thrust_coeff_N_s2 * rotor.max_rotor_speed_rad_s ** 2
    f_base = Minv[:, 0:3] @ ca.vertcat(thrust_N, torque_Nm[0], torque_Nm[1])
    f_base = f_base + _thrust_shift(f_base, f_min, f_max, ca.fmin, ca.fmax, ca.mmax, ca.mmin)
    f_yaw = Minv[:, 3] * torque_Nm[2]
    s = _yaw_scale(f_base, f_yaw, f_min, f_max, ca.if_else, ca.fmin, ca.fmax, ca.SX(1.0))
    f = ca.fmin(ca.fmax(f_base + s * f_yaw, f_min), f_max)
    return ca.sqrt(f / rotor.thrust_coeff_N_s2)


def mix_to_rotor_speed(thrust_N: float, torque_Nm: np.ndarray, rotor: RotorParams) -> np.ndarray:
    """Numeric counterpart of :func:`mix_to_rotor_speed_sx` (used with the ``"core"`` law)."""
    Minv = rotor.mixer_matrix()
    tau = np.asarray(torque_Nm, float)
    f_min = rotor.thrust_coeff_N_s2 * rotor.min_rotor_speed_rad_s ** 2
    f_max = rotor.thrust_coeff_N_s2 * rotor.max_rotor_speed_rad_s ** 2
    f_base = Minv[:, 0:3] @ np.array([thrust_N, tau[0], tau[1]])
    f_base = f_base + _thrust_shift(f_base, f_min, f_max, min, max, np.max, np.min)
    f_yaw = Minv[:, 3] * tau[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = _yaw_scale(f_base, f_yaw, f_min, f_max, np.where, np.minimum, np.maximum, 1.0)
    f = np.clip(f_base + float(s) * f_yaw, f_min, f_max)
    return np.sqrt(f / rotor.thrust_coeff_N_s2)


__all__ = ["FlightControllerParams", "attitude_torque_sx", "mix_to_rotor_speed_sx", "mix_to_rotor_speed"]

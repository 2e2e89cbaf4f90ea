"""Rotors of one quadrotor: thrust/drag coefficients (Table 2), X mixer, rotor-speed limits, flapping.

Body frame {O_i}: x forward, y right, z down; each rotor's thrust points along -z.
Rotor j sits at (x_j, y_j, 0) on an X frame of arm length a:
rotor 0 front-right (+x, +y), 1 rear-left (-x, -y), 2 front-left (+x, -y), 3 rear-right (-x, +y)
(the PX4 quad-X order); rotors 0 and 1 spin counter-clockwise seen from above, 2 and 3 clockwise.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

ROTORS_PER_VEHICLE = 4
# Rotor placement on the X frame as multiples of a/sqrt(2), PX4 quad-X order.
_ROTOR_XY_UNIT = np.array([[1.0, 1.0], [-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0]]) / np.sqrt(2.0)
# Reaction (drag) torque about body +z (down) per unit k_m * omega^2; a rotor spinning
# counter-clockwise seen from above pushes the body clockwise seen from above, i.e. +z (down).
_ROTOR_YAW_SIGN = np.array([1.0, 1.0, -1.0, -1.0])

# Paper Table 2 ([39]) coefficients.
PAPER_THRUST_COEFF_N_S2 = 1.2953e-5
PAPER_DRAG_COEFF_NM_S2 = 1.0368e-7
# First-order blade-flapping coefficient (decision D3 in docs/plant_model.md): thrust
# direction tilts away from the rotor-relative air velocity by this many rad per m/s.
DEFAULT_FLAPPING_RAD_PER_M_S = 0.01


@dataclass(frozen=True)
class RotorParams:
    """Rotor set of one quadrotor.

    Attributes
    ----------
    thrust_coeff_N_s2 : float
        k_f, thrust per rotor f = k_f * omega^2 [N/(rad/s)^2] (Table 2).
    drag_coeff_Nm_s2 : float
        k_m, reaction torque per rotor q = k_m * omega^2 [N m/(rad/s)^2] (Table 2).
    arm_length_m : float
        Distance from the vehicle COM to each rotor hub [m].
    max_vehicle_thrust_N : float
        T_m: the vehicle thrust with all four rotors at maximum speed [N].
    min_rotor_speed_rad_s : float
        Idle speed of a running rotor [rad/s].
    flapping_rad_per_m_s : float
        First-order flapping coefficient k_b [rad/(m/s)]; 0 disables flapping.
    """

    thrust_coeff_N_s2: float = PAPER_THRUST_COEFF_N_S2
    drag_coeff_Nm_s2: float = PAPER_DRAG_COEFF_NM_S2
    arm_length_m: float = 0.225
    max_vehicle_thrust_N: float = 33.0
    min_rotor_speed_rad_s: float = 50.0
    flapping_rad_per_m_s: float = DEFAULT_FLAPPING_RAD_PER_M_S

    def __post_init__(self) -> None:
        for name in ("thrust_coeff_N_s2", "drag_coeff_Nm_s2", "arm_length_m", "max_vehicle_thrust_N"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} = {value} must be finite and > 0")
        if not 0.0 <= self.min_rotor_speed_rad_s < self.max_rotor_speed_rad_s:
            raise ValueError(f"min_rotor_speed_rad_s = {self.min_rotor_speed_rad_s} must be in "
                             f"[0, max_rotor_speed_rad_s = {self.max_rotor_speed_rad_s:.1f})")
        if not 0.0 <= self.flapping_rad_per_m_s <= 0.2:
            raise ValueError(f"flapping_rad_per_m_s = {self.flapping_rad_per_m_s} must be in [0, 0.2]")

    @property
    def max_rotor_speed_rad_s(self) -> float:
        """omega_max with 4 k_f omega_max^2 = T_m [rad/s]."""
        return float(np.sqrt(self.max_vehicle_thrust_N / (ROTORS_PER_VEHICLE * self.thrust_coeff_N_s2)))

    @property
    def rotor_positions_m(self) -> np.ndarray:
        """(4, 3) rotor hub positions in {O_i} [m]."""
        xy = _ROTOR_XY_UNIT * self.arm_length_m
        return np.column_stack([xy, np.zeros(ROTORS_PER_VEHICLE)])

    def allocation_matrix(self) -> np.ndarray:
        """A (4x4) with [T, tau_x, tau_y, tau_z] = A f for rotor thrusts f [N].

        Notes
        -----
        A rotor thrust f_j along -z at r_j = (x_j, y_j, 0) gives r_j x (-f_j e3) =
        (-y_j f_j, x_j f_j, 0); its reaction torque is s_j (k_m/k_f) f_j about +z.
        """
        r = self.rotor_positions_m
        ratio = self.drag_coeff_Nm_s2 / self.thrust_coeff_N_s2
        return np.vstack([np.ones(4), -r[:, 1], r[:, 0], _ROTOR_YAW_SIGN * ratio])

    def mixer_matrix(self) -> np.ndarray:
        """A^{-1}: rotor thrusts [N] from [T, tau_x, tau_y, tau_z] [N, N m; {O_i}]."""
        return np.linalg.inv(self.allocation_matrix())


def rotor_wrench_sx(rotor_speed_rad_s: ca.SX, params: RotorParams) -> tuple[ca.SX, ca.SX]:
    """Total thrust magnitude T [N] and body torque [N m; {O_i}] from 4 rotor speeds."""
    f = params.thrust_coeff_N_s2 * rotor_speed_rad_s ** 2
    wrench = ca.DM(params.allocation_matrix()) @ f
    return wrench[0], wrench[1:4]


def flapped_thrust_direction_sx(hub_velocity_body_m_s: ca.SX, params: RotorParams) -> ca.SX:
    """Unit thrust direction in {O_i} tilted by first-order blade flapping.

    Notes
    -----
    The rotor disc tilts away from the in-plane rotor-relative air velocity v_h
    (still air: minus the hub velocity), by k_b |v_h| for small angles:
    d = normalise(-e3 - k_b (v_x, v_y, 0)) with v the hub velocity in {O_i}.
    The thrust then opposes the horizontal motion (the "rotor drag" of
    Mahony, Kumar & Corke 2012). The induced moment about the COM cancels over
    four equally loaded rotors and is neglected.
    """
    k_b = params.flapping_rad_per_m_s
    d = ca.vertcat(-k_b * hub_velocity_body_m_s[0], -k_b * hub_velocity_body_m_s[1], -1.0)
    return d / ca.norm_2(d)


def flapped_thrust_direction(hub_velocity_body_m_s: np.ndarray, params: RotorParams) -> np.ndarray:
    """Numeric counterpart of :func:`flapped_thrust_direction_sx`."""
    v = np.asarray(hub_velocity_body_m_s, dtype=float)
    d = np.array([-params.flapping_rad_per_m_s * v[0], -params.flapping_rad_per_m_s * v[1], -1.0])
    return d / np.linalg.norm(d)

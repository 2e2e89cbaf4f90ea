"""Tube of Proposition 2 (36)-(41), re-derived, and the disturbance bounds (31).

Derivation (full text in docs/model_and_sets.md, "Tube"); frames and laws as
in :mod:`feedback`. Zero initial tracking error (Algorithm 1 starts with
``zeta(0) = zeta_bar(0)``).

Disturbances (Lemma 3, (27)-(31)), units made consistent
  ``L_F = n T_m Delta_R`` [N], ``L_tau = sum |l_i| T_m Delta_R`` [N m],
  ``b_t = b_0t + L_F/m_t`` [m/s^2], ``b_r = b_0r + |M_t^{-1}| L_tau`` [rad/s^2]
  (the paper adds N m to rad/s^2 in (31)).

Rotational part (cascade, replaces (B.1)-(B.5)): with ``e_w = omega0 - omega_r``,
``de_w/dt = -k2 M_t^{-1} e_w + (eta1(omega_r) - eta1(omega0)) + d_r`` so
``d|e_w|^2/2 <= -(k2/lambda_max(M_t) - L1)|e_w|^2 + |e_w| b_r`` and
``|e_w| <= E_w = b_r / beta2``, ``beta2 = k2/lambda_max(M_t) - L1 > 0`` (the paper's
beta2 with lambda_min and without its Young terms). Then
``dPsi/dt = -k1 |e|^2 - e^T e_w <= -|e| (k1 |e| - E_w)`` and, since ``|e| = sin(theta)``,
``theta <= asin(E_w/k1)`` is invariant: ``L_R = E_w / k1 < 1`` (beta1 = k1 - E_w > 0).
Relative rate ``|omega0 - Q omega_bar| = |k1 e + e_w| <= k1 L_R + E_w = 2 E_w``.
Both ``omega0`` and ``omega_r`` stay in the ball ``|w| <= omega_max`` used for L1, L3
when the nominal obeys ``|omega_bar| <= omega_max - 2 E_w`` (43).

Torque: ``|tau_0d - Q tau_bar| <= 2|M| s (a_max + w_m^2) + |M| (w_m + k1) x_max
+ L3 k1 L_R + k2 sqrt(2 c*)`` with ``s = 2 sin(theta_max/2)``,
``a_max = |M^{-1}| (tau_m + L3 w_m / 2)`` the nominal angular acceleration bound.

Translational part (exact): per axis ``p'' = -(k3 p + k4 p')/m_t + w`` with
``|w| <= W = b_t + L2 L_R``, ``L2 = F_max/(m_t cos(theta_max/2))`` bounding
``|(R0 - R_bar0) F_bar0|/m_t <= L2 |e|``. The system is the same scalar filter
on every axis, so with impulse responses ``h_p, h_v`` the peak-to-peak bounds
``|p~| <= |h_p|_1 W``, ``|v~| <= |h_v|_1 W``, ``Delta_F = |k3 h_p + k4 h_v|_1 W``
are exact worst cases (replacing (B.8)-(B.12), whose beta3 condition is not needed).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavts_controller.airframe import Airframe, SystemModel
from mavts_controller.lipschitz import lipschitz_L1, lipschitz_L3
from mavts_controller.wrench_set import WrenchSet

# Lemma 2 constant k_t = exp(-(k_t + 1)).
K_T = 0.2785
# Grid of the impulse responses: points and length in slowest time constants.
L1_GRID_POINTS = 20001
L1_HORIZON_TIME_CONSTANTS = 40.0
# |l1 - l2| below this fraction of |l1| counts as a double root.
REPEATED_ROOT_TOL = 1e-6
# Trapezoid rule on |h| is accurate to ~1e-7 here; the bounds are inflated by this factor.
L1_SAFETY = 1.0 + 1e-5


class Prop2ConditionError(ValueError):
    """A gain condition of Proposition 2 fails: which, its value, its bound and what would satisfy it.

    Attributes
    ----------
    condition : ``beta2``, ``beta1`` or ``rate_tube``.
    value, bound : the condition is ``value > bound`` (beta2, beta1) or ``value < bound`` (rate tube).
    margin : how far the condition is from holding, in the value's unit (negative: fails by that much).
    needed : the smallest gain (``k1_min``, ``k2_min``) or largest rotational disturbance
        (``b_r_max_rad_s2``) that would satisfy it, the other gains and bounds unchanged.
    """

    def __init__(self, message: str, condition: str, value: float, bound: float, margin: float,
                 needed: dict[str, float]) -> None:
        super().__init__(message)
        self.condition, self.value, self.bound, self.margin, self.needed = condition, value, bound, margin, needed


@dataclass(frozen=True)
class DisturbanceBudget:
    """(27)-(31) with consistent units."""

    delta_R: float  # attitude-tracking bound used [-]
    delta_R_prop1: float  # what Prop. 1 with our attitude gains guarantees [-]
    L_F_N: float
    L_tau_Nm: float
    b_t_m_s2: float
    b_r_rad_s2: float


@dataclass(frozen=True)
class TubeRadii:
    """Radii of the tube (41), ours.

    Attributes
    ----------
    attitude_error : L_R, bound on |e| = sin(theta) [-].
    attitude_angle_rad : bound on the rotation angle of R_bar0^T R0 [rad].
    angular_velocity_rad_s : bound on |omega0 - R0^T R_bar0 omega_bar0| [rad/s].
    position_m : bound on |p0 - p_bar0| [m].
    velocity_m_s : bound on |v0 - v_bar0| [m/s].
    force_N : Delta_F, bound on |F_0d - F_bar0| [N].
    torque_Nm : Delta_tau, bound on |tau_0d - R0^T R_bar0 tau_bar0| [N m].
    """

    attitude_error: float
    attitude_angle_rad: float
    angular_velocity_rad_s: float
    position_m: float
    velocity_m_s: float
    force_N: float
    torque_Nm: float


@dataclass(frozen=True)
class TubeAnalysis:
    """Everything Proposition 2 needs and gives (for the model report and tests)."""

    radii: TubeRadii
    disturbance: DisturbanceBudget
    L1: float
    L2: float
    L3: float
    omega_m_rad_s: float
    beta1: float
    beta2: float
    lyapunov_level: float  # bound on Psi = 1 - cos(theta_max)
    rate_error_rad_s: float  # bound on |e_w| = |omega0 - omega_r|
    translational_disturbance_m_s2: float  # W
    l1_position_s2: float  # |h_p|_1
    l1_velocity_s: float  # |h_v|_1
    l1_force: float  # |k3 h_p + k4 h_v|_1 [N/(m/s^2)]


def prop1_attitude_bound(airframe: Airframe) -> float:
    """Delta_R >= |(R_i - R_bar_i) e3| guaranteed by Prop. 1 (A.1)-(A.16), our constants.

    Notes
    -----
    ``V_a = Psi + |w~|^2/2 + kappa1 b~^2/2``,
    ``dV_a <= -(k_i1 - 1/2)|e|^2 - (k_i2 - 1/2)|w~|^2 - kappa1 gamma1 (2 delta - 1)/(2 delta) b~^2 + C1``,
    ``C1 = 3 k_t eps b_a + delta kappa1 gamma1 b_a^2 / 2`` (3 components of tanh, Lemma 2).
    With ``Psi <= |e|^2`` on ``Psi <= 1``: ``V_a <= c* = C1 max(1/(k_i1 - 1/2), 1/(2 k_i2 - 1),
    delta/(gamma1 (2 delta - 1)))``, and ``|(R - R_bar) e3| <= 2 sin(theta/2) = sqrt(2 Psi)
    <= sqrt(2 c*)``; minimised over ``delta > 1/2``. Ignores actuator dynamics.
    """
    g = airframe.attitude_gains
    b_a = airframe.disturbance_bounds.b_a_rad_s2
    if g.k_i1 <= 0.5 or g.k_i2 <= 0.5:
        return math.inf
    best = math.inf
    for delta in np.linspace(0.51, 20.0, 400):
        c1 = 3.0 * K_T * g.eps * b_a + delta * g.kappa1 * g.gamma1 * b_a**2 / 2.0
        c_star = c1 * max(1.0 / (g.k_i1 - 0.5), 1.0 / (2.0 * g.k_i2 - 1.0), delta / (g.gamma1 * (2.0 * delta - 1.0)))
        if c_star <= 1.0:
            best = min(best, math.sqrt(2.0 * c_star))
    return best


def disturbance_budget(model: SystemModel, airframe: Airframe) -> DisturbanceBudget:
    """Lemma 3 and (31) with the configured attitude-tracking bound Delta_R."""
    db = airframe.disturbance_bounds
    T_m = airframe.vehicle.max_thrust_N
    dR = db.attitude_tracking_delta_R
    L_F = model.n * T_m * dR
    L_tau = float(np.sum(np.linalg.norm(model.l_m, axis=1))) * T_m * dR
    return DisturbanceBudget(
        delta_R=dR,
        delta_R_prop1=prop1_attitude_bound(airframe),
        L_F_N=L_F,
        L_tau_Nm=L_tau,
        b_t_m_s2=db.b_0t_m_s2 + L_F / model.m_t_kg,
        b_r_rad_s2=db.b_0r_rad_s2 + float(np.linalg.norm(model.M_t_inv, 2)) * L_tau,
    )


def second_order_l1_norms(k3: float, k4: float, m_t_kg: float) -> tuple[float, float, float]:
    """L1 norms of the impulse responses of ``p'' = -(k3 p + k4 p')/m + w``.

    Returns ``(|h_p|_1 [s^2], |h_v|_1 [s], |k3 h_p + k4 h_v|_1 [kg])``.
    """
    a, b = k3 / m_t_kg, k4 / m_t_kg
    root = np.sqrt(complex(b * b - 4.0 * a))
    l1, l2 = (-b + root) / 2.0, (-b - root) / 2.0
    slowest = float(-max(l1.real, l2.real))
    t = np.linspace(0.0, L1_HORIZON_TIME_CONSTANTS / slowest, L1_GRID_POINTS)
    if abs(l1 - l2) < REPEATED_ROOT_TOL * abs(l1):  # critically damped: limit of the formula
        lam = float(l1.real)
        h_p = t * np.exp(lam * t)
        h_v = (1.0 + lam * t) * np.exp(lam * t)
    else:  # 1/(s^2 + b s + a) = (1/(s - l1) - 1/(s - l2))/(l1 - l2)
        e1, e2 = np.exp(l1 * t), np.exp(l2 * t)
        h_p = ((e1 - e2) / (l1 - l2)).real
        h_v = ((l1 * e1 - l2 * e2) / (l1 - l2)).real
    return (
        L1_SAFETY * float(np.trapezoid(np.abs(h_p), t)),
        L1_SAFETY * float(np.trapezoid(np.abs(h_v), t)),
        L1_SAFETY * float(np.trapezoid(np.abs(k3 * h_p + k4 * h_v), t)),
    )


def tube_analysis(model: SystemModel, airframe: Airframe, wrench_set: WrenchSet) -> TubeAnalysis:
    """Compute Proposition 2 (ours) for the airframe's gains.

    Raises
    ------
    Prop2ConditionError
        (a ValueError) naming the violated condition (beta2 > 0, beta1 > 0 i.e. L_R < 1,
        2 E_w < omega_max), its value and bound.
    """
    g = airframe.gains
    omega_m = airframe.limits.omega_max_rad_s
    M = model.M_t_kg_m2
    lam_max = float(np.linalg.eigvalsh(M)[-1])
    L1 = lipschitz_L1(M, omega_m)
    L3 = lipschitz_L3(M, omega_m)
    dist = disturbance_budget(model, airframe)
    b_r = dist.b_r_rad_s2

    beta2 = g.k2 / lam_max - L1
    if beta2 <= 0.0:
        raise Prop2ConditionError(
            f"Prop. 2 condition beta2 = k2/lambda_max(M_t) - L1 = {beta2:.6g} must be > 0 "
            f"(k2={g.k2}, lambda_max={lam_max:.4g}, L1={L1:.4g})",
            "beta2", beta2, 0.0, beta2, {"k2_min": lam_max * L1})
    e_w = b_r / beta2
    beta1 = g.k1 - e_w
    if beta1 <= 0.0:
        raise Prop2ConditionError(
            f"Prop. 2 condition beta1 = k1 - E_w = {beta1:.6g} must be > 0, i.e. L_R = E_w/k1 < 1 "
            f"(k1={g.k1}, E_w={e_w:.4g} rad/s)",
            "beta1", beta1, 0.0, beta1, {"k1_min": e_w})
    L_R = e_w / g.k1
    theta_max = math.asin(L_R)
    c = 1.0 - math.cos(theta_max)
    x_max = g.k1 * L_R + e_w
    if x_max >= omega_m:
        # x_max = 2 E_w = 2 b_r / beta2 < omega_m  <=>  k2 > lambda_max (2 b_r / omega_m + L1)
        raise Prop2ConditionError(
            f"Prop. 2: rate tube k1 L_R + E_w = {x_max:.4g} rad/s must be < omega_max = {omega_m} rad/s "
            "(otherwise the tightened rate set is empty); raise k2",
            "rate_tube", x_max, omega_m, omega_m - x_max,
            {"k2_min": lam_max * (2.0 * b_r / omega_m + L1), "b_r_max_rad_s2": beta2 * omega_m / 2.0})
    s = 2.0 * math.sin(theta_max / 2.0)
    M_norm = float(np.linalg.norm(M, 2))
    a_max = float(np.linalg.norm(model.M_t_inv, 2)) * (wrench_set.tau_m_Nm + L3 * omega_m / 2.0)
    delta_tau = 2.0 * M_norm * s * (a_max + omega_m**2) + M_norm * (omega_m + g.k1) * x_max + L3 * g.k1 * L_R + g.k2 * e_w

    F_max = math.hypot(wrench_set.F_m_h_N, wrench_set.F_z_centre_N + wrench_set.F_m_z_N)
    L2 = F_max / (model.m_t_kg * math.cos(theta_max / 2.0))
    W = dist.b_t_m_s2 + L2 * L_R
    n_p, n_v, n_f = second_order_l1_norms(g.k3, g.k4, model.m_t_kg)
    radii = TubeRadii(
        attitude_error=float(L_R),
        attitude_angle_rad=float(theta_max),
        angular_velocity_rad_s=float(x_max),
        position_m=float(n_p * W),
        velocity_m_s=float(n_v * W),
        force_N=float(n_f * W),
        torque_Nm=float(delta_tau),
    )
    return TubeAnalysis(
        radii=radii,
        disturbance=dist,
        L1=L1,
        L2=L2,
        L3=L3,
        omega_m_rad_s=omega_m,
        beta1=beta1,
        beta2=beta2,
        lyapunov_level=c,
        rate_error_rad_s=e_w,
        translational_disturbance_m_s2=W,
        l1_position_s2=n_p,
        l1_velocity_s=n_v,
        l1_force=n_f,
    )


def compute_tube(model: SystemModel, airframe: Airframe, wrench_set: WrenchSet) -> TubeRadii:
    """Tube radii of Proposition 2 (ours); raises ValueError on violated gain conditions."""
    return tube_analysis(model, airframe, wrench_set).radii


@dataclass(frozen=True)
class TightenedSets:
    """Sets of the nominal NMPC (42)-(44), shrunk by the tube.

    Attributes
    ----------
    obstacle_inflation_m : add to every obstacle radius (position tube) [m].
    nominal_wrench_set : S5_bar x S7_bar for the nominal input (same centre as U_w).
    F_bar_m_h_N, F_bar_m_z_N, tau_bar_m_Nm, F_z_centre_N : its parameters:
        ``F_x^2 + F_y^2 <= F_bar_m_h^2``, ``|F_z + F_z_centre| <= F_bar_m_z``, ``|tau| <= tau_bar_m``.
    omega_bar_max_rad_s : ``|omega_bar| <= omega_max - rate tube`` [rad/s].
    tilt_cos_band : (lo, hi) for ``lo <= e3^T R_bar0 e3 <= hi`` used by the NMPC.
    tilt_cos_margin_tube : ``2 sin(theta_max/2)`` >= |e3^T (R0 - R_bar0) e3| [-].
    tilt_band_literal_empty : the band shrunk by the full margin is empty.
    force_tightening_N, torque_tightening_Nm : what was actually taken off.
    input_tightening_complete : both equal the tube's Delta_F, Delta_tau.
    """

    obstacle_inflation_m: float
    nominal_wrench_set: WrenchSet
    F_bar_m_h_N: float
    F_bar_m_z_N: float
    tau_bar_m_Nm: float
    F_z_centre_N: float
    omega_bar_max_rad_s: float
    tilt_cos_band: tuple[float, float]
    tilt_cos_margin_tube: float
    tilt_band_literal_empty: bool
    force_tightening_N: float
    torque_tightening_Nm: float
    input_tightening_complete: bool


def tightened_sets(airframe: Airframe, wrench_set: WrenchSet, tube: TubeRadii) -> TightenedSets:
    """(43)-(44) with our policy when the tube does not fit (``airframe.tightening``).

    Notes
    -----
    * Obstacles: radius + ``tube.position_m`` (paper: 1.5 + 0.3033 = 1.8033 m).
    * Rate: ``omega_max - tube.angular_velocity_rad_s``.
    * Inputs: ``S5 ⊖ B(dF)``, ``S7 ⊖ B(dtau)`` with ``dF = min(Delta_F, force_cap_N)``,
      ``dtau = min(Delta_tau, torque_cap_fraction tau_m)``; complete iff no cap was hit.
    * Tilt: ``|e3^T (R0 - R_bar0) e3| <= |(Q - I) e3| <= 2 sin(theta_max/2)``; if the band
      shrunk by it is empty (PAPER-NOTES 3) each side is shrunk by
      ``tilt_margin_fraction`` of the half-width instead.

    Raises
    ------
    ValueError
        If the rate set is empty or the nominal wrench set does not contain
        the hover wrench of the tilt band (then the NMPC cannot hover).
    """
    lim = airframe.limits
    pol = airframe.tightening
    omega_bar = lim.omega_max_rad_s - tube.angular_velocity_rad_s
    if omega_bar <= 0.0:
        raise ValueError(f"tightened rate bound omega_max - rate tube = {omega_bar:.4g} rad/s must be > 0")
    dF = min(tube.force_N, pol.force_cap_N)
    dtau = min(tube.torque_Nm, pol.torque_cap_fraction * wrench_set.tau_m_Nm)
    nominal = wrench_set.shrunk(dF, dtau)
    margin = 2.0 * math.sin(tube.attitude_angle_rad / 2.0)
    # e3^T R e3 <= 1 always holds: an upper bound of 1 constrains nothing and is not
    # tightened (otherwise a level load, e.g. one resting on the ground, would be excluded).
    upper_vacuous = lim.tilt_cos_max >= 1.0
    lo, hi = lim.tilt_cos_min + margin, (1.0 if upper_vacuous else lim.tilt_cos_max - margin)
    empty = lo > hi
    if empty:
        shrink = pol.tilt_margin_fraction * 0.5 * (lim.tilt_cos_max - lim.tilt_cos_min)
        lo, hi = lim.tilt_cos_min + shrink, (1.0 if upper_vacuous else lim.tilt_cos_max - shrink)
    # The nominal must be able to hold the load still anywhere in its band.
    mg = (airframe.load.mass_kg + airframe.n * airframe.vehicle.mass_kg) * airframe.gravity_m_s2
    need_h = mg * math.sqrt(max(0.0, 1.0 - lo * lo))
    need_z = max(abs(nominal.F_z_centre_N - mg * lo), abs(nominal.F_z_centre_N - mg * hi))
    if nominal.F_m_h_N < need_h or nominal.F_m_z_N < need_z:
        raise ValueError(
            f"tightened wrench set (F_bar_m_h={nominal.F_m_h_N:.4g} N, F_bar_m_z={nominal.F_m_z_N:.4g} N) cannot hold "
            f"the load in the tilt band [{lo:.4g}, {hi:.4g}]: needs >= {need_h:.4g} N and >= {need_z:.4g} N; "
            "lower tightening.force_cap_N or raise wrench_set.force_margin_N"
        )
    return TightenedSets(
        obstacle_inflation_m=tube.position_m,
        nominal_wrench_set=nominal,
        F_bar_m_h_N=nominal.F_m_h_N,
        F_bar_m_z_N=nominal.F_m_z_N,
        tau_bar_m_Nm=nominal.tau_m_Nm,
        F_z_centre_N=nominal.F_z_centre_N,
        omega_bar_max_rad_s=omega_bar,
        tilt_cos_band=(lo, hi),
        tilt_cos_margin_tube=margin,
        tilt_band_literal_empty=empty,
        force_tightening_N=dF,
        torque_tightening_Nm=dtau,
        input_tightening_complete=bool(dF == tube.force_N and dtau == tube.torque_Nm),
    )


def hover_force_N(rotation: np.ndarray, weight_N: float) -> np.ndarray:
    """Body-frame force holding the load still: ``F = -m_t g R0^T e3`` [N; {F_c}]."""
    return -weight_N * np.asarray(rotation, dtype=float)[2, :]

"""Fill the NMPC's settings from an airframe, its wrench set, tube and terminal sets.

This is the only place where the NMPC meets the model's modules
(``airframe``, ``wrench_set``, ``tube``, ``terminal``); everything numeric the
NMPC needs passes through here, so a reader can check each number against
the paper in one file.

The ``mpc:`` section of an airframe YAML may hold::

    weights:  {q11, q12, r1, q21, q22, r2, h11, h21, h22: overrides of the
               airframe gains used by the NMPC cost, slack_quadratic, slack_linear}
    options:  {solver, codegen, sqp_iterations, first_solve_iterations,
               step_tolerance, qp_tolerance, refinement_damping,
               refinement_qp_tolerance, time_budget_s, obstacle_slots,
               tilt_margin, omega_margin_rad_s, ...: MpcConfig's fields}
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from mavts_controller.airframe import Airframe, SystemModel
from mavts_controller.mpc.types import MpcConfig, MpcConstraints, MpcWeights, NominalModel, Obstacle
from mavts_controller.wrench_set import WrenchSet

COST_WEIGHT_NAMES = ("q11", "q12", "r1", "q21", "q22", "r2", "h11", "h21", "h22")
SLACK_WEIGHT_NAMES = ("slack_quadratic", "slack_linear")
CONFIG_OPTION_NAMES = tuple(f.name for f in fields(MpcConfig)
                            if f.name not in ("horizon_steps", "sample_s"))
MARGIN_OPTION_NAMES = ("tilt_margin", "omega_margin_rad_s")
DEFAULT_TILT_MARGIN = 0.01
"""Margin (in e3ᵀR0e3) by which the nominal's band is narrower than the
paper's 0.8..0.85 on each side: covers the attitude tracking error the
feedback achieves (|Δ(e3ᵀR0e3)| ≤ |R0e3 − R̄0e3| ≤ θ̃) plus the real-time
iteration's own constraint error; docs/nmpc.md, decision D3."""
DEFAULT_OMEGA_MARGIN_RAD_S = 0.0
"""Extra margin below the tube-tightened rate bound ω̄max."""
CONVERGED_OPTIONS = {"sqp_iterations": 40, "step_tolerance": 1e-3, "refinement_damping": 0.0,
                     "refinement_qp_tolerance": 1e-6}
"""``mpc.options`` (or ``mpc_config`` overrides) of the converged SQP: iterate until ‖Δw‖∞ ≤ 1e-3,
undamped and with accurate QPs after the first iteration (docs/nmpc.md D6); the time budget still
stops it early (status ``iteration_budget``)."""


@dataclass(frozen=True)
class TightenedNumbers:
    """The numbers of (43)-(44) the NMPC uses (from ``tube.tightened_sets`` or a shim)."""

    obstacle_inflation_m: float
    F_bar_m_h_N: float
    F_bar_m_z_N: float
    F_z_centre_N: float
    tau_bar_m_Nm: float
    omega_bar_max_rad_s: float
    tilt_cos_band: tuple[float, float] | None = None


def tightened_numbers(model: SystemModel, airframe: Airframe, wrench_set: WrenchSet,
                      tube_radii: object) -> TightenedNumbers:
    """Tightened sets (43)-(44).

    Uses ``tube.tightened_sets`` when it exists; otherwise (shim) the
    Pontryagin differences written out: obstacle radius + position tube,
    ``F̄m,h = F_m,h − Δ_F``, ``F̄m,z = F_m,z − Δ_F``, ``τ̄m = τ_m − Δ_τ``,
    ``ω̄max = ω_max − ω-tube``.
    """
    from mavts_controller import tube as tube_mod
    if hasattr(tube_mod, "tightened_sets"):
        ts = tube_mod.tightened_sets(airframe, wrench_set, tube_radii)
        return TightenedNumbers(
            obstacle_inflation_m=float(ts.obstacle_inflation_m),
            F_bar_m_h_N=float(ts.F_bar_m_h_N), F_bar_m_z_N=float(ts.F_bar_m_z_N),
            F_z_centre_N=float(getattr(ts, "F_z_centre_N", wrench_set.F_z_centre_N)),
            tau_bar_m_Nm=float(ts.tau_bar_m_Nm),
            omega_bar_max_rad_s=float(ts.omega_bar_max_rad_s),
            tilt_cos_band=tuple(float(v) for v in ts.tilt_cos_band))
    r = tube_radii
    return TightenedNumbers(
        obstacle_inflation_m=float(r.position_m),  # type: ignore[attr-defined]
        F_bar_m_h_N=wrench_set.F_m_h_N - float(r.force_N),  # type: ignore[attr-defined]
        F_bar_m_z_N=wrench_set.F_m_z_N - float(r.force_N),  # type: ignore[attr-defined]
        F_z_centre_N=wrench_set.F_z_centre_N,
        tau_bar_m_Nm=wrench_set.tau_m_Nm - float(r.torque_Nm),  # type: ignore[attr-defined]
        omega_bar_max_rad_s=airframe.limits.omega_max_rad_s
        - float(r.angular_velocity_rad_s))  # type: ignore[attr-defined]


def mpc_weights(airframe: Airframe) -> MpcWeights:
    """Cost weights: the airframe gains, overridden by ``mpc.weights`` entries."""
    g = airframe.gains
    over = dict(airframe.mpc.weights)
    unknown = set(over) - set(COST_WEIGHT_NAMES) - set(SLACK_WEIGHT_NAMES)
    if unknown:
        raise ValueError(f"mpc.weights has unknown keys {sorted(unknown)}; allowed "
                         f"{list(COST_WEIGHT_NAMES + SLACK_WEIGHT_NAMES)}")
    values = {name: float(over.get(name, getattr(g, name))) for name in COST_WEIGHT_NAMES}
    values.update({name: float(over[name]) for name in SLACK_WEIGHT_NAMES if name in over})
    return MpcWeights(**values, k6=g.k6, k7=g.k7, k8=g.k8, k9=g.k9)


def mpc_config(airframe: Airframe, **overrides: object) -> MpcConfig:
    """MpcConfig from ``mpc.horizon_s``, ``mpc.sample_s`` and ``mpc.options``."""
    given = dict(airframe.mpc.options)
    unknown = set(given) - set(CONFIG_OPTION_NAMES) - set(MARGIN_OPTION_NAMES)
    if unknown:
        raise ValueError(f"mpc.options has unknown keys {sorted(unknown)}; allowed "
                         f"{sorted(CONFIG_OPTION_NAMES + MARGIN_OPTION_NAMES)}")
    opts = {k: v for k, v in given.items() if k in CONFIG_OPTION_NAMES}
    opts.update(overrides)
    return MpcConfig(horizon_steps=airframe.mpc.horizon_steps, sample_s=airframe.mpc.sample_s,
                     **opts)  # type: ignore[arg-type]


def option(airframe: Airframe, name: str, default: float) -> float:
    """A numeric ``mpc.options`` entry (margins) with its default."""
    return float(dict(airframe.mpc.options).get(name, default))


def mpc_constraints(airframe: Airframe, tight: TightenedNumbers, eps_r: float, eps_t: float,
                    obstacles: tuple[Obstacle, ...]) -> MpcConstraints:
    """MpcConstraints of the nominal problem (decisions D3, D4 of docs/nmpc.md)."""
    lim = airframe.limits
    omega_margin = option(airframe, "omega_margin_rad_s", DEFAULT_OMEGA_MARGIN_RAD_S)
    if "tilt_margin" in dict(airframe.mpc.options) or tight.tilt_cos_band is None:
        tilt_margin = option(airframe, "tilt_margin", DEFAULT_TILT_MARGIN)
        # e3^T R e3 <= 1 always: an upper bound of 1 is no constraint and is not tightened.
        lo = lim.tilt_cos_min + tilt_margin
        hi = 1.0 if lim.tilt_cos_max >= 1.0 else lim.tilt_cos_max - tilt_margin
    else:  # the tube module's band (its tightening policy, PAPER-NOTES 3)
        lo, hi = tight.tilt_cos_band
        tilt_margin = min(lo - lim.tilt_cos_min, lim.tilt_cos_max - hi)
    if not lo < hi:
        raise ValueError(f"mpc.options.tilt_margin = {tilt_margin} leaves an empty tilt band "
                         f"[{lo}, {hi}] (bound < {(lim.tilt_cos_max - lim.tilt_cos_min) / 2})")
    omega_bar = tight.omega_bar_max_rad_s - omega_margin
    if omega_bar <= 0.0:
        raise ValueError(f"tightened rate bound omega_bar_max = {omega_bar:.4g} rad/s, bound > 0")
    return MpcConstraints(
        tilt_cos_min=lo, tilt_cos_max=hi, omega_max_rad_s=omega_bar,
        force_h_centre_N=np.zeros(2), force_h_radius_N=tight.F_bar_m_h_N,
        force_z_min_N=-tight.F_z_centre_N - tight.F_bar_m_z_N,
        force_z_max_N=-tight.F_z_centre_N + tight.F_bar_m_z_N,
        torque_max_Nm=tight.tau_bar_m_Nm, eps_r=eps_r, eps_t=eps_t,
        obstacles=tuple(obstacles), obstacle_inflation_m=tight.obstacle_inflation_m)


def nominal_model(model: SystemModel) -> NominalModel:
    """NominalModel (m_t, M_t, g) of a SystemModel."""
    return NominalModel(model.m_t_kg, np.array(model.M_t_kg_m2), model.gravity_m_s2)


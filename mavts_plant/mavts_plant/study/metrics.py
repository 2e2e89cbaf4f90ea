"""Metrics of one simulated run: the keys of ``metrics.json``.

Definitions (docs/plant_model.md, "Metrics"):

* ``final_position_error_m`` / ``final_attitude_error_rad``: max over the last
  ``settle_window_s`` (2 s) of ||p0 - p_d|| and ||log(R_d^T R0)||.
* ``stable``: the run did not diverge and both final errors are within the goal
  tolerances c1 (0.15 m) and c2 (0.1 rad) of Problem 1.
* ``min_obstacle_clearance_m``: min over time and obstacles of ||p0 - c|| - r (negative inside).
* ``max_tube_excursion_ratio``: max of ||p0 - p_bar|| / position-tube radius (null without a tube).
* the other tubes of (41) and the input side of Remark 2 (:func:`tube_excursions`; null without a tube):
  ``max_attitude_tube_excursion_ratio`` (||log(R_bar^T R0)|| over the tube's angle asin(L_R)),
  ``max_velocity_tube_excursion_ratio``, ``max_angular_velocity_tube_excursion_ratio``,
  ``wrench_outside_admissible_fraction`` (feedback ticks whose u_0,d lay outside U_w before the
  allocator projected it) and ``max_wrench_outside_admissible`` ({``force_N``, ``torque_Nm``}: the
  largest distance of F_0,d from S5 [N] and of tau_0,d from S7 [N m]).
* ``position_overshoot_m``: how far the COM went past the goal along the start-to-goal
  direction, max(0, max_t -(p0(t) - p_d) . u) with u = (p0(0) - p_d)/||p0(0) - p_d||;
  for a start at the goal, max_t ||p0 - p_d||.
* ``constraints.<name>``: ``min_margin`` (see :mod:`mavts_plant.monitors`) and ``violated``.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from mavts_plant.monitors import ConstraintLimits, constraint_margins, obstacle_clearance_m, wrench_outside
from mavts_plant.study.simulator import SimulationResult

# metrics.json format version (bump when a key changes meaning).
METRICS_VERSION = 1
# Windows of the attitude-tracking figures [s]: the loop time constants over which the
# tube's effective disturbance bounds average (docs/model_and_sets.md 4; paper_6quad.yaml).
TRACKING_FORCE_WINDOW_S = 0.28
TRACKING_TORQUE_WINDOW_S = 0.67
# A margin counts as violated below minus this: a command exactly on a bound (e.g. the
# allocation's T_i = T_m, margin -7e-15 N) is on the set, not outside it.
VIOLATION_TOLERANCE = 1e-9


def rotation_angle_rad(R_rel: np.ndarray) -> np.ndarray:
    """Angle ||log(R)|| of rotations (..., 3, 3) [rad] from the trace (clipped for round-off)."""
    tr = np.trace(R_rel, axis1=-2, axis2=-1)
    return np.arccos(np.clip(0.5 * (tr - 1.0), -1.0, 1.0))


def _finite_or_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _window_mean_max(x: np.ndarray, window_samples: int) -> float:
    """max over t of |mean of x over the window ending at t| for x (T, 3)."""
    if x.shape[0] < window_samples:
        window_samples = max(1, x.shape[0])
    c = np.cumsum(np.vstack([np.zeros((1, 3)), x]), axis=0)
    means = (c[window_samples:] - c[:-window_samples]) / window_samples
    return float(np.linalg.norm(means, axis=1).max())


def attitude_tracking(result: SimulationResult) -> dict[str, Any] | None:
    """Lemma 3's quantities as the plant produced them (beside the Delta_R the tube assumes).

    * ``delta_R_*``: per vehicle ||(R_i - R_bar_i) e3|| (median, p99, max over time and vehicles).
    * ``force_error_*_N``, ``torque_error_*_Nm``: ||sum_i (Y_i - Y_bar_i)|| and
      ||sum_i l_i x (Y_i - Y_bar_i)|| with Y_i - Y_bar_i = -T_i R0^T (R_i - R_bar_i) e3 ((27)-(29),
      commanded thrusts, {F_c}): instantaneous max and the max of their mean over the loop time
      constants (``TRACKING_*_WINDOW_S``), the way the tube's effective bounds are read.
    * ``delta_R_equivalent_force`` / ``_torque``: the Delta_R for which (28) / (29) would give those
      window means (L_F = n T_m Delta_R, L_tau = sum |l_i| T_m Delta_R).
    """
    s = result.series
    if result.joint_offsets_m is None or s.t_s.size < 2:
        return None
    z_actual, z_command = s.vehicle_rotation[..., 2], s.vehicle_rotation_cmd[..., 2]  # R_i e3 in {E}
    dz = z_actual - z_command
    per_vehicle = np.linalg.norm(dz, axis=2)
    dY = -np.einsum("tv,tji,tvj->tvi", s.thrust_cmd_N, s.rotation, dz)  # {F_c}
    dF = dY.sum(axis=1)
    dtau = np.cross(result.joint_offsets_m[None], dY).sum(axis=1)
    dt = float(s.t_s[1] - s.t_s[0])
    force_window = _window_mean_max(dF, max(1, int(round(TRACKING_FORCE_WINDOW_S / dt))))
    torque_window = _window_mean_max(dtau, max(1, int(round(TRACKING_TORQUE_WINDOW_S / dt))))
    T_m = result.max_thrust_N
    n = result.joint_offsets_m.shape[0]
    arm_sum_m = float(np.sum(np.linalg.norm(result.joint_offsets_m, axis=1)))
    return {"delta_R_configured": result.attitude_tracking_delta_R,
            "delta_R_median": float(np.median(per_vehicle)),
            "delta_R_p99": float(np.percentile(per_vehicle, 99)),
            "delta_R_max": float(per_vehicle.max()),
            "force_error_max_N": float(np.linalg.norm(dF, axis=1).max()),
            "force_error_window_max_N": force_window,
            "torque_error_max_Nm": float(np.linalg.norm(dtau, axis=1).max()),
            "torque_error_window_max_Nm": torque_window,
            "delta_R_equivalent_force": force_window / (n * T_m),
            "delta_R_equivalent_torque": torque_window / (arm_sum_m * T_m) if arm_sum_m > 0 else None}


def _max_or_none(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(x.max()) if x.size else None


def tube_excursions(result: SimulationResult) -> dict[str, Any]:
    """Every tube of (41) and Remark 2's input set, measured on the run (module docstring).

    Ratios > 1 leave that tube. The attitude ratio is ||log(R_bar0^T R0)|| / asin(L_R) (the tube
    ||e|| = sin(theta) <= L_R as an angle); velocity and rate ratios are the controller's own
    (``ControlDiagnostics.velocity_tube_ratio``, ``rate_tube_ratio``), as is the margin of u_0,d in
    U_w. A wrench counts as outside at a margin below ``-VIOLATION_TOLERANCE``. Samples without the
    tube-MPC's diagnostics (NaN) and samples whose attitude radius is at or below 0 (no tube to measure
    against: an infinite or undefined ratio) are skipped.
    """
    s = result.series
    with np.errstate(invalid="ignore", divide="ignore"):
        angle = rotation_angle_rad(np.einsum("tji,tjk->tik", s.nominal_rotation, s.rotation))
        attitude = angle / np.arcsin(np.clip(s.tube_attitude, 0.0, 1.0))
    force, torque = wrench_outside(s.wrench_margin)
    ticks = np.isfinite(force)
    outside = (force > VIOLATION_TOLERANCE) | (torque > VIOLATION_TOLERANCE)
    return {
        "max_attitude_tube_excursion_ratio": _max_or_none(attitude),
        "max_velocity_tube_excursion_ratio": _max_or_none(s.velocity_tube_ratio),
        "max_angular_velocity_tube_excursion_ratio": _max_or_none(s.rate_tube_ratio),
        "wrench_outside_admissible_fraction": float(outside[ticks].mean()) if ticks.any() else None,
        "max_wrench_outside_admissible": {"force_N": _max_or_none(force), "torque_Nm": _max_or_none(torque)}
        if ticks.any() else None,
    }


def compute_metrics(result: SimulationResult) -> dict[str, Any]:
    """The metrics dictionary of a run (JSON-ready: floats, bools, None)."""
    s, rs, sc = result.series, result.realised, result.realised.scenario
    t = s.t_s
    if t.size == 0:
        raise ValueError("the run recorded no samples")
    pos_err = np.linalg.norm(s.position_m - rs.goal_position_m, axis=1)
    att_err = rotation_angle_rad(np.einsum("ji,tjk->tik", rs.goal_rotation, s.rotation))
    window = t >= t[-1] - sc.settle_window_s - 1e-9
    final_pos = float(pos_err[window].max())
    final_att = float(att_err[window].max())
    finished = (not result.diverged) and t[-1] >= sc.duration_s - 1e-6
    stable = bool(finished and final_pos <= sc.position_tolerance_m and final_att <= sc.attitude_tolerance_rad)

    if rs.obstacle_radii_m.size:
        clearance = float(obstacle_clearance_m(s.position_m, rs.obstacle_centres_m, rs.obstacle_radii_m).min())
    else:
        clearance = np.inf
    dev = np.linalg.norm(s.position_m - s.nominal_position_m, axis=1)
    ratio = dev / s.tube_position_m
    ratio = ratio[np.isfinite(ratio)]
    tube_ratio = float(ratio.max()) if ratio.size else np.nan
    start = s.position_m[0]
    span = np.linalg.norm(start - rs.goal_position_m)
    if span > 1e-6:
        u = (start - rs.goal_position_m) / span
        overshoot = float(max(0.0, np.max(-(s.position_m - rs.goal_position_m) @ u)))
    else:
        overshoot = float(pos_err.max())

    limits = ConstraintLimits(tilt_cos_lo=sc.constraints.load_tilt_cos[0], tilt_cos_hi=sc.constraints.load_tilt_cos[1],
                              joint_cos_min=sc.constraints.joint_cos_min, max_thrust_N=result.max_thrust_N,
                              angular_rate_max_rad_s=sc.constraints.angular_rate_max_rad_s)
    margins = constraint_margins(limits, s.rotation, s.vehicle_rotation, s.angular_velocity_rad_s, s.thrust_cmd_N,
                                 s.thrust_actual_N)
    constraints = {name: {"min_margin": float(m.min()), "violated": bool(m.min() < -VIOLATION_TOLERANCE)}
                   for name, m in margins.items()}
    if result.diverged:
        for entry in constraints.values():
            entry["violated"] = True

    solve_ms = np.array([r.solve_time_s for r in result.mpc], dtype=float) * 1e3
    solve_ms = solve_ms[np.isfinite(solve_ms)]
    pct = (lambda q: float(np.percentile(solve_ms, q))) if solve_ms.size else (lambda q: None)
    mpc = {"solves": len(result.mpc), "failures": int(sum(not r.success for r in result.mpc)),
           "fallbacks": int(sum(r.fallback not in ("none", "") for r in result.mpc)),
           "median_solve_ms": pct(50), "p99_solve_ms": pct(99),
           "max_solve_ms": float(solve_ms.max()) if solve_ms.size else None}

    # Vehicle-1 attitude tracking error ||R_1 - R_bar_1|| style angle, as Fig. 16.
    veh_err = rotation_angle_rad(np.einsum("tji,tjk->tik", s.vehicle_rotation_cmd[:, 0], s.vehicle_rotation[:, 0]))
    tube = result.tube
    metrics: dict[str, Any] = {
        "metrics_version": METRICS_VERSION,
        "seed": result.settings.seed,
        "config": result.airframe_name,
        "scenario": sc.name,
        "controller": result.settings.controller,
        "actuator_time_constant_s": result.actuator.time_constant_s,
        "actuator_delay_s": result.actuator.delay_s,
        "duration_s": sc.duration_s,
        "simulated_s": result.simulated_s,
        "stable": stable,
        "diverged": result.diverged,
        "divergence_reason": result.divergence_reason,
        "goal_tolerances": {"position_m": sc.position_tolerance_m, "attitude_rad": sc.attitude_tolerance_rad,
                            "settle_window_s": sc.settle_window_s},
        "final_position_error_m": final_pos,
        "final_attitude_error_rad": final_att,
        "min_obstacle_clearance_m": _finite_or_none(clearance),
        "max_tube_excursion_ratio": _finite_or_none(tube_ratio),
        **tube_excursions(result),
        "position_overshoot_m": overshoot,
        "constraints": constraints,
        "constraints_fulfilled": bool(not any(c["violated"] for c in constraints.values())
                                      and (not np.isfinite(clearance) or clearance >= 0.0)),
        "mpc": mpc,
        "max_vehicle1_attitude_error_rad": float(np.nanmax(veh_err)) if veh_err.size else None,
        "attitude_tracking": None if result.diverged else attitude_tracking(result),
        "tube": None if tube is None else {k: _finite_or_none(float(getattr(tube, k))) for k in
                                           ("attitude_error", "angular_velocity_rad_s", "position_m",
                                            "velocity_m_s", "force_N", "torque_Nm") if hasattr(tube, k)},
        "initial_position_m": rs.initial_position_m.tolist(),
        "initial_yaw_rad": rs.initial_yaw_rad,
        "obstacles": [{"center_m": c.tolist(), "radius_m": float(r)}
                      for c, r in zip(rs.obstacle_centres_m, rs.obstacle_radii_m)],
        "disturbance": dict(sc.disturbance.__dict__),
        "plant": dict(result.extra),
        "wall_time_s": result.wall_time_s,
        "real_time_factor": result.simulated_s / result.wall_time_s if result.wall_time_s > 0 else None,
    }
    return metrics

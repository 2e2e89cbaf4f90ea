"""The time series a controls engineer watches beside the 3D scene, as plain JSON-ready dicts.

One function per plot channel; each value carries its unit in its name. The simulator and the
HIL ``viz`` node fill them from their own sources, so both streams have the same fields (the
simulator has no bus: it sends no ``link`` channel). Angles against their bands:

* tilt: e3' R0 e3 in [a, b] (the band), also as the angle acos(e3' R0 e3) [deg];
* joints: the angle between the load's and vehicle i's z axes, acos(e3' R0' R_i e3) [deg], against
  its limit acos(L_c) (14).
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from mavts_plant.study.scene import SceneGeometry, Snapshot

PLOT_NAMES = ("position_error", "tilt", "joints", "thrust", "solver", "link")
FALLBACK_CODES = {"none": 0, "shifted": 1, "terminal": 2, "hold": 3}


def _norm(v: np.ndarray) -> float:
    return float(np.linalg.norm(v)) if np.all(np.isfinite(v)) else math.nan


def _finite(x: float) -> float | None:
    """JSON has no NaN: a missing value is null."""
    return float(x) if math.isfinite(x) else None


def position_error(snapshot: Snapshot) -> dict[str, Any]:
    """|p0 - p0d| to the goal, |p0 - p_bar| to the nominal and the position tube radius [m]."""
    p0 = np.asarray(snapshot.position_m, dtype=float)
    goal = snapshot.goal_position_m
    e = p0 - np.asarray(goal, dtype=float) if goal is not None else np.full(3, math.nan)
    nominal = snapshot.nominal_positions_m
    e_nom = _norm(p0 - np.asarray(nominal, dtype=float).reshape(-1, 3)[0]) if nominal is not None and len(nominal) else math.nan
    return {"t_s": snapshot.t_s, "error_goal_m": _finite(_norm(e)), "error_x_m": _finite(e[0]),
            "error_y_m": _finite(e[1]), "error_z_m": _finite(e[2]), "error_nominal_m": _finite(e_nom),
            "tube_position_m": _finite(snapshot.tube_position_m)}


def tilt(geometry: SceneGeometry, snapshot: Snapshot) -> dict[str, Any]:
    """e3' R0 e3 against the band [a, b], and the same as angles [deg]."""
    c = float(np.asarray(snapshot.rotation)[2, 2])
    a, b = geometry.tilt_cos_band
    deg = math.degrees
    return {"t_s": snapshot.t_s, "tilt_cos": c, "band_min_cos": a, "band_max_cos": b,
            "tilt_deg": deg(math.acos(min(max(c, -1.0), 1.0))), "band_min_deg": deg(math.acos(b)),
            "band_max_deg": deg(math.acos(a))}


def joints(geometry: SceneGeometry, snapshot: Snapshot) -> dict[str, Any] | None:
    """Joint angles acos(e3' R0' R_i e3) [deg] against acos(L_c); None without vehicle attitudes."""
    if snapshot.vehicle_rotation is None:
        return None
    z0 = np.asarray(snapshot.rotation)[:, 2]
    cos = [float(np.clip(z0 @ np.asarray(R)[:, 2], -1.0, 1.0)) for R in snapshot.vehicle_rotation]
    return {"t_s": snapshot.t_s, "angle_deg": [math.degrees(math.acos(c)) for c in cos], "joint_cos": cos,
            "limit_deg": math.degrees(math.acos(geometry.joint_cos_min)), "joint_cos_min": geometry.joint_cos_min}


def thrust(geometry: SceneGeometry, snapshot: Snapshot) -> dict[str, Any]:
    """Measured and commanded thrust per vehicle against T_m [N]."""
    def listed(values: np.ndarray | None) -> list[float | None]:
        return [] if values is None else [_finite(float(v)) for v in values]
    return {"t_s": snapshot.t_s, "thrust_N": listed(snapshot.thrust_N), "thrust_cmd_N": listed(snapshot.thrust_cmd_N),
            "max_thrust_N": geometry.max_thrust_N}


def solver(t_s: float, solve_time_s: float, success: bool, fallback: str, solves: int, failures: int) -> dict[str, Any]:
    """The last NMPC solve: time [ms], success, fallback in use (name and code), counts since start."""
    return {"t_s": t_s, "solve_time_ms": _finite(1e3 * solve_time_s), "success": bool(success),
            "fallback": fallback, "fallback_code": FALLBACK_CODES.get(fallback, -1), "solves": int(solves),
            "failures": int(failures)}


def link(t_s: float, online: Sequence[bool], failsafe: Sequence[bool], frames_dropped: Sequence[int],
         setpoint_age_s: float, setpoints_stale: bool, setpoint_outages: int) -> dict[str, Any]:
    """Swarmlink health per vehicle (online, frames dropped) and the failsafes (vehicle side, setpoints stale)."""
    return {"t_s": t_s, "online": [bool(v) for v in online], "failsafe": [bool(v) for v in failsafe],
            "vehicles_online": int(sum(bool(v) for v in online)), "failsafes_active": int(sum(bool(v) for v in failsafe)),
            "frames_dropped": [int(v) for v in frames_dropped], "setpoint_age_s": float(setpoint_age_s),
            "setpoints_stale": bool(setpoints_stale), "setpoint_outages": int(setpoint_outages)}


def state_plots(geometry: SceneGeometry, snapshot: Snapshot) -> dict[str, dict[str, Any]]:
    """The plots that come from a snapshot alone (position error, tilt, joints, thrust), by name."""
    out = {"position_error": position_error(snapshot), "tilt": tilt(geometry, snapshot),
           "thrust": thrust(geometry, snapshot)}
    joint_values = joints(geometry, snapshot)
    if joint_values is not None:
        out["joints"] = joint_values
    return out

"""``scripts/mavts model --config NAME [--json FILE]``: derived model quantities vs the paper.

Prints m_t, M_t (8), w_c, l_i, B (13), T_m, L_c, U_w (Lemma 1), L1, L2, L3,
the disturbance bounds (31), every tube radius (Prop. 2), the tightened sets
(43)-(44) and the terminal levels, each next to the paper's value where the
paper gives one. ``--json`` writes the same numbers (keys in ``JSON_KEYS``).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np

from mavts_controller.airframe import build_system_model, load_airframe
from mavts_controller.terminal import terminal_levels
from mavts_controller.tube import tightened_sets, tube_analysis
from mavts_controller.wrench_set import admissible_wrench_set, max_torque_radius

# Values printed by the paper for its simulation airframe (sec. 5.1).
PAPER_VALUES = {
    "F_m_h_N": 35.0,
    "F_m_z_N": 42.0,
    "tau_m_Nm": 15.2,
    "L1": 1.363,
    "L2": 3.0,
    "L3": 2.0936,
    "L_c": 0.7,
    "omega_max_rad_s": 1.0,
    "tube.attitude_error": 0.1563,
    "tube.position_m": 0.3033,
    "obstacle_inflation_m": 0.3033,
}
JSON_KEYS = (
    "m_t_kg", "M_t_kg_m2", "w_c_m", "vehicle_positions_m", "l_m", "B", "T_m_N", "L_c",
    "F_m_h_N", "F_m_z_N", "tau_m_Nm", "L1", "L2", "L3", "omega_max_rad_s", "tube",
)


def build_report(config: str) -> dict[str, Any]:
    """All derived quantities of an airframe as a JSON-ready dict."""
    af = load_airframe(config)
    model = build_system_model(af)
    ws = admissible_wrench_set(model, af)
    ta = tube_analysis(model, af, ws)
    r = ta.radii
    tight = tightened_sets(af, ws, r)
    eps_r, eps_t = terminal_levels(model, af, ws, r, tight)
    paper_set_tau = max_torque_radius(model, af, 35.0, 42.0, model.weight_N) if af.name == "paper_6quad" else None
    d = ta.disturbance
    return {
        "config": af.name,
        "m_t_kg": model.m_t_kg,
        "M_t_kg_m2": np.asarray(model.M_t_kg_m2).tolist(),
        "w_c_m": np.asarray(model.w_c_m).tolist(),
        "vehicle_positions_m": np.asarray(model.vehicle_positions_m).tolist(),
        "l_m": np.asarray(model.l_m).tolist(),
        "B": np.asarray(model.B).tolist(),
        "T_m_N": af.vehicle.max_thrust_N,
        "L_c": af.joint_cos_min,
        "F_m_h_N": ws.F_m_h_N,
        "F_m_z_N": ws.F_m_z_N,
        "tau_m_Nm": ws.tau_m_Nm,
        "F_z_centre_N": ws.F_z_centre_N,
        "L1": ta.L1,
        "L2": ta.L2,
        "L3": ta.L3,
        "omega_max_rad_s": af.limits.omega_max_rad_s,
        "disturbance": {
            "b_0t_m_s2": af.disturbance_bounds.b_0t_m_s2,
            "b_0r_rad_s2": af.disturbance_bounds.b_0r_rad_s2,
            "b_a_rad_s2": af.disturbance_bounds.b_a_rad_s2,
            "delta_R": d.delta_R,
            "delta_R_prop1": d.delta_R_prop1,
            "L_F_N": d.L_F_N,
            "L_tau_Nm": d.L_tau_Nm,
            "b_t_m_s2": d.b_t_m_s2,
            "b_r_rad_s2": d.b_r_rad_s2,
            "translational_W_m_s2": ta.translational_disturbance_m_s2,
        },
        "tube": {
            "attitude_error": r.attitude_error,
            "attitude_angle_rad": r.attitude_angle_rad,
            "angular_velocity_rad_s": r.angular_velocity_rad_s,
            "rate_error_e_omega_rad_s": ta.rate_error_rad_s,
            "position_m": r.position_m,
            "velocity_m_s": r.velocity_m_s,
            "force_N": r.force_N,
            "torque_Nm": r.torque_Nm,
        },
        "tightened": {
            "obstacle_inflation_m": tight.obstacle_inflation_m,
            "F_bar_m_h_N": tight.F_bar_m_h_N,
            "F_bar_m_z_N": tight.F_bar_m_z_N,
            "F_z_centre_N": tight.F_z_centre_N,
            "tau_bar_m_Nm": tight.tau_bar_m_Nm,
            "omega_bar_max_rad_s": tight.omega_bar_max_rad_s,
            "tilt_cos_band": list(tight.tilt_cos_band),
            "tilt_cos_margin_tube": tight.tilt_cos_margin_tube,
            "tilt_band_literal_empty": tight.tilt_band_literal_empty,
            "force_tightening_N": tight.force_tightening_N,
            "torque_tightening_Nm": tight.torque_tightening_Nm,
            "input_tightening_complete": tight.input_tightening_complete,
        },
        "terminal": {"eps_r": eps_r, "eps_t": eps_t},
        # The paper's numbers belong to its six-vehicle airframe only.
        "paper": (
            dict(PAPER_VALUES, tau_m_of_paper_S5_in_our_check_Nm=paper_set_tau)
            if paper_set_tau is not None
            else {k: PAPER_VALUES[k] for k in ("L_c", "omega_max_rad_s")}
        ),
    }


def _finite(obj: Any) -> Any:
    """JSON has no inf/nan: replace them by None (e.g. an unbounded Prop. 1 value)."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    return obj


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        return np.array2string(np.asarray(v), precision=4, suppress_small=True, max_line_width=120)
    return str(v)


def print_report(rep: dict[str, Any], out: Any = None) -> None:
    """Human-readable table: ours | paper (to ``out``, default stdout)."""
    out = sys.stdout if out is None else out
    paper = rep["paper"]
    w = out.write
    w(f"MAVTS model report: {rep['config']}\n")
    for key in ("m_t_kg", "M_t_kg_m2", "w_c_m", "vehicle_positions_m", "l_m", "B"):
        w(f"{key}:\n{_fmt(rep[key])}\n" if isinstance(rep[key], list) else f"{key}: {_fmt(rep[key])}\n")
    w(f"{'quantity':34s} {'ours':>14s} {'paper':>10s}\n")
    rows = [(k, rep[k]) for k in ("T_m_N", "L_c", "F_m_h_N", "F_m_z_N", "F_z_centre_N", "tau_m_Nm", "L1", "L2", "L3", "omega_max_rad_s")]
    rows += [(f"disturbance.{k}", v) for k, v in rep["disturbance"].items()]
    rows += [(f"tube.{k}", v) for k, v in rep["tube"].items()]
    rows += [(f"tightened.{k}", v) for k, v in rep["tightened"].items()]
    rows += [(f"terminal.{k}", v) for k, v in rep["terminal"].items()]
    for k, v in rows:
        short = k.split(".", 1)[-1] if k.startswith("tightened.") else k
        pv = paper.get(k, paper.get(short, ""))
        w(f"{k:34s} {_fmt(v):>14s} {_fmt(pv):>10s}\n")
    if "tau_m_of_paper_S5_in_our_check_Nm" in paper:
        w(f"(the paper's S5 (35 N, 42 N, centre m_t g) admits tau_m <= "
          f"{paper['tau_m_of_paper_S5_in_our_check_Nm']:.4g} N m by our support-function check; paper 15.2)\n")


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see module docstring)."""
    parser = argparse.ArgumentParser(prog="mavts model", description=__doc__.splitlines()[0])
    parser.add_argument("--config", required=True, help="airframe name (paper_6quad, prototype_3quad) or YAML path")
    parser.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    parser.add_argument("--failed-vehicle", metavar="K", help="also the sets left when vehicle K (or 'all') fails")
    args = parser.parse_args(argv)
    try:
        rep = build_report(args.config)
        if args.failed_vehicle is not None:
            from mavts_controller.tools import vehicle_loss_report
            rep["vehicle_loss"] = vehicle_loss_report.build(args.config, args.failed_vehicle)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print_report(rep)
    if "vehicle_loss" in rep:
        print("\nsets left after a vehicle failure (vehicle_loss_report):\n"
              + vehicle_loss_report.markdown(rep["vehicle_loss"]), end="")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(_finite(rep), fh, indent=2, allow_nan=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

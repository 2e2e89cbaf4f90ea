"""``scripts/mavts model --config NAME [--json FILE] [--markdown]``: derived model quantities vs the paper.

Prints m_t, M_t (8), w_c, l_i, B (13), T_m, L_c, U_w (Lemma 1), L1, L2, L3,
the disturbance bounds (31), every tube radius (Prop. 2), the tightened sets
(43)-(44), the constraints the NMPC imposes and the terminal levels, each
next to the paper's value where the paper gives one. ``--json`` writes the
same numbers (keys in ``JSON_KEYS``); ``--markdown`` prints them as the table
the docs' generated blocks use (``mavts_controller.tools.doc_blocks``).

The ``nmpc`` and ``terminal`` sections come from the calls the controller
makes when it builds the NMPC (``mpc.configure`` and ``terminal_levels`` with
the NMPC's weights, as in ``algorithm.TubeMpcController``), so they are the
numbers the NMPC uses. ``tightened.tilt_cos_band_tube_policy`` is the band of
the tube module's own policy (``tightening.tilt_margin_fraction``); the NMPC
uses it only when the airframe's ``mpc.options`` has no ``tilt_margin``.

``tube_worst_case`` is Prop. 2 with the worst-case bounds of Section 5.1.1 (``feasible`` and
the radii, or the failing condition with its margin and the gain that would satisfy it) and
``input_tightening`` says how much of U_w the capped (44) leaves and what the exact (44)
would need (:mod:`mavts_controller.guarantee`); ``--measured-delta-r`` adds a worst-case
case with a measured Δ_R (e.g. a campaign's per-vehicle p99).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np

from mavts_controller.airframe import build_system_model, load_airframe
from mavts_controller.guarantee import input_tightening, tube_worst_case
from mavts_controller.mpc import configure
from mavts_controller.terminal import terminal_levels
from mavts_controller.tube import tightened_sets, tube_analysis
from mavts_controller.wrench_set import admissible_wrench_set, max_torque_radius

# Values printed by the paper for its simulation airframe (sec. 5.1).
PAPER_VALUES = {
    "m_t_kg": 11.726,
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
    "horizon_steps": 7,
    "sample_s": 0.1,
    "state_tilt_cos_band": [0.8, 0.85],
}
# Row labels of the Markdown tables: dotted report key -> (quantity, unit).
LABELS = {
    "m_t_kg": ("total mass m_t (8)", "kg"),
    "M_0_kg_m2": ("load inertia M0 (homogeneous box)", "kg m²"),
    "M_t_kg_m2": ("inertia M_t (8) about the system COM", "kg m²"),
    "T_m_N": ("largest vehicle thrust T_m", "N"),
    "L_c": ("joint range L_c (14)", ""),
    "F_m_h_N": ("U_w: S5 horizontal radius F_m,h (Lemma 1)", "N"),
    "F_m_z_N": ("U_w: S5 vertical half-height F_m,z", "N"),
    "F_z_centre_N": ("U_w: S5 vertical centre (hover force)", "N"),
    "tau_m_Nm": ("U_w: S7 radius τ_m", "N m"),
    "paper.tau_m_of_paper_S5_in_our_check_Nm": ("τ_m our check allows for the paper's S5", "N m"),
    "L1": ("Lipschitz constant L1 (36)", "1/s"),
    "L2": ("L2 (38), per unit ‖e‖", "m/s²"),
    "L3": ("Lipschitz constant L3 (39)", "kg m²/s"),
    "omega_max_rad_s": ("rate bound ω_max", "rad/s"),
    "disturbance.b_0t_m_s2": ("effective translational disturbance b_0t", "m/s²"),
    "disturbance.b_0r_rad_s2": ("effective rotational disturbance b_0r", "rad/s²"),
    "disturbance.delta_R": ("vehicle tracking bound Δ_R (Lemma 3), assumed", ""),
    "disturbance.delta_R_prop1": ("Δ_R guaranteed by Prop. 1 with our gains", ""),
    "disturbance.L_F_N": ("force error bound L_F = n T_m Δ_R", "N"),
    "disturbance.L_tau_Nm": ("torque error bound L_τ", "N m"),
    "disturbance.b_t_m_s2": ("b_t (31)", "m/s²"),
    "disturbance.b_r_rad_s2": ("b_r (31)", "rad/s²"),
    "disturbance.translational_W_m_s2": ("translational budget W = b_t + L2 L_R", "m/s²"),
    "tube.attitude_error": ("attitude tube ‖e‖ ≤ L_R (41)", ""),
    "tube.attitude_angle_rad": ("attitude tube as an angle θ_max", "rad"),
    "tube.angular_velocity_rad_s": ("rate tube", "rad/s"),
    "tube.position_m": ("position tube (41)", "m"),
    "tube.velocity_m_s": ("velocity tube", "m/s"),
    "tube.force_N": ("force tube Δ_F", "N"),
    "tube.torque_Nm": ("torque tube Δ_τ", "N m"),
    "tightened.omega_bar_max_rad_s": ("tightened rate bound ω̄_max = ω_max − rate tube", "rad/s"),
    "tightened.tilt_cos_band_tube_policy": ("tube policy band (tilt_margin_fraction), not the NMPC's", ""),
    "tightened.tilt_cos_margin_tube": ("literal tilt tightening 2 sin(θ_max/2)", ""),
    "tightened.tilt_band_literal_empty": ("literal tightened tilt band empty", ""),
    "tightened.force_tightening_N": ("force taken off U_w", "N"),
    "tightened.torque_tightening_Nm": ("torque taken off U_w", "N m"),
    "tightened.input_tightening_complete": ("input tightening by the full tube", ""),
    "nmpc.state_tilt_cos_band": ("tilt band a ≤ e3ᵀR0e3 ≤ b of the state", ""),
    "nmpc.tilt_cos_band": ("nominal tilt band the NMPC imposes", ""),
    "nmpc.tilt_margin": ("margin of the nominal tilt band (mpc.options.tilt_margin)", ""),
    "nmpc.omega_bar_max_rad_s": ("nominal rate bound the NMPC imposes", "rad/s"),
    "nmpc.obstacle_inflation_m": ("obstacle inflation (43)", "m"),
    "nmpc.F_bar_m_h_N": ("nominal S̄5 horizontal radius", "N"),
    "nmpc.tau_bar_m_Nm": ("nominal S̄7 radius τ̄_m", "N m"),
    "nmpc.horizon_steps": ("horizon N", ""),
    "nmpc.sample_s": ("sample time δt", "s"),
    "terminal.eps_r": ("terminal level ε_r (Prop. 3)", ""),
    "terminal.eps_t": ("terminal level ε_t (Prop. 4)", ""),
    "tube_worst_case.bounds.per_component": ("worst case: uniform bound per component (5.1.1)", ""),
    "tube_worst_case.bounds.vehicles_t_m_s2": ("worst case: vehicles' d_i,t on the load, n m_i √3 b / m_t", "m/s²"),
    "tube_worst_case.bounds.vehicles_r_rad_s2": ("worst case: vehicles' d_i,t as load rotation", "rad/s²"),
    "tube_worst_case.bounds.b_0t_m_s2": ("worst case b_0t = √3 b + vehicles' part", "m/s²"),
    "tube_worst_case.bounds.b_0r_rad_s2": ("worst case b_0r = √3 b + vehicles' part", "rad/s²"),
    "tube_worst_case.delta_R": ("worst case: Δ_R of Prop. 1", ""),
    "tube_worst_case.feasible": ("worst-case tube exists (Prop. 2, Δ_R of Prop. 1)", ""),
    "tube_worst_case.failing_condition": ("worst case: first failing condition", ""),
    "tube_worst_case.margin": ("worst case: its margin (negative: fails by)", ""),
    "tube_worst_case.cases.configured_delta_R.feasible": ("worst-case bounds, configured Δ_R: tube exists", ""),
    "tube_worst_case.cases.configured_delta_R.failing_condition": ("… first failing condition", ""),
    "tube_worst_case.cases.configured_delta_R.margin": ("… its margin", ""),
    "tube_worst_case.cases.configured_delta_R.needed.k2_min": ("… k2 that would satisfy it", "N m s"),
    "tube_worst_case.cases.configured_delta_R.needed.b_r_max_rad_s2": ("… or largest b_r with k2 as is", "rad/s²"),
    "tube_worst_case.cases.configured_delta_R.k2_min_all_conditions": ("… k2 for which every condition holds",
                                                                        "N m s"),
    "input_tightening.complete": ("(44) taken off in full", ""),
    "input_tightening.exact_empty": ("exact (44) empty", ""),
    "input_tightening.delta_F_N": ("Δ_F to take off S5", "N"),
    "input_tightening.force_room_N": ("room in S5: min(F_m,h, F_m,z)", "N"),
    "input_tightening.delta_tau_Nm": ("Δ_τ to take off S7", "N m"),
    "input_tightening.torque_room_Nm": ("room in S7: τ_m", "N m"),
    "input_tightening.force_taken_N": ("force taken off (capped)", "N"),
    "input_tightening.torque_taken_Nm": ("torque taken off (capped)", "N m"),
    "input_tightening.remaining_fraction_force": ("volume fraction of S5 the capped S̄5 keeps", ""),
    "input_tightening.remaining_fraction_torque": ("volume fraction of S7 the capped S̄7 keeps", ""),
    "input_tightening.W_max_these_gains_m_s2": ("exact (44) non-empty needs W ≤ (k3, k4 as is)", "m/s²"),
    "input_tightening.delta_F_lower_bound_any_k3_k4_N": ("Δ_F ≥ m_t W for any k3, k4", "N"),
    "input_tightening.W_max_any_k3_k4_m_s2": ("exact (44) non-empty needs W ≤ (any k3, k4)", "m/s²"),
    "input_tightening.F_m_z_needed_N": ("… or an S5 with F_m,z, F_m,h ≥", "N"),
    "input_tightening.torque_scale_needed": ("… and Δ_τ scaled by", ""),
}
JSON_KEYS = (
    "m_t_kg", "M_t_kg_m2", "w_c_m", "vehicle_positions_m", "l_m", "B", "T_m_N", "L_c",
    "F_m_h_N", "F_m_z_N", "tau_m_Nm", "L1", "L2", "L3", "omega_max_rad_s", "tube", "nmpc", "terminal",
    "tube_worst_case", "input_tightening",
)


def build_report(config: str, measured_delta_R: float | None = None) -> dict[str, Any]:
    """All derived quantities of an airframe as a JSON-ready dict.

    ``measured_delta_R`` adds the worst-case tube with that Δ_R (``tube_worst_case.cases``).
    """
    af = load_airframe(config)
    model = build_system_model(af)
    ws = admissible_wrench_set(model, af)
    ta = tube_analysis(model, af, ws)
    r = ta.radii
    tight = tightened_sets(af, ws, r)
    # The NMPC's own numbers, by the calls TubeMpcController makes.
    numbers = configure.tightened_numbers(model, af, ws, r)
    eps_r, eps_t = terminal_levels(model, af, ws, r, numbers, configure.mpc_weights(af))
    cons = configure.mpc_constraints(af, numbers, eps_r, eps_t, ())
    paper_set_tau = max_torque_radius(model, af, 35.0, 42.0, model.weight_N) if af.name == "paper_6quad" else None
    d = ta.disturbance
    return {
        "config": af.name,
        "m_t_kg": model.m_t_kg,
        "M_0_kg_m2": np.asarray(af.load.inertia_kg_m2).tolist(),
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
            "tilt_cos_band_tube_policy": list(tight.tilt_cos_band),
            "tilt_cos_margin_tube": tight.tilt_cos_margin_tube,
            "tilt_band_literal_empty": tight.tilt_band_literal_empty,
            "force_tightening_N": tight.force_tightening_N,
            "torque_tightening_Nm": tight.torque_tightening_Nm,
            "input_tightening_complete": tight.input_tightening_complete,
        },
        "nmpc": {
            "tilt_cos_band": [cons.tilt_cos_min, cons.tilt_cos_max],
            "state_tilt_cos_band": [af.limits.tilt_cos_min, af.limits.tilt_cos_max],
            "tilt_margin": cons.tilt_cos_min - af.limits.tilt_cos_min,
            "omega_bar_max_rad_s": cons.omega_max_rad_s,
            "obstacle_inflation_m": cons.obstacle_inflation_m,
            "F_bar_m_h_N": cons.force_h_radius_N,
            "tau_bar_m_Nm": cons.torque_max_Nm,
            "horizon_steps": af.mpc.horizon_steps,
            "sample_s": af.mpc.sample_s,
        },
        "terminal": {"eps_r": cons.eps_r, "eps_t": cons.eps_t},
        "tube_worst_case": tube_worst_case(model, af, ws, d.delta_R_prop1, measured_delta_R),
        "input_tightening": input_tightening(model, ws, ta, tight),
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


def lookup(rep: dict[str, Any], key: str) -> Any:
    """The report's value at a dotted key (``tube.position_m``); KeyError names the key."""
    value: Any = rep
    for part in key.split("."):
        if not isinstance(value, dict) or part not in value:
            raise KeyError(f"the model report has no '{key}' (known: {', '.join(LABELS)})")
        value = value[part]
    return value


def paper_value(rep: dict[str, Any], key: str) -> Any:
    """The paper's value for a dotted key, or "" where the paper gives none."""
    paper = rep["paper"]
    return paper.get(key, paper.get(key.split(".", 1)[-1], "")) if not key.startswith("paper.") else ""


def _rows(rep: dict[str, Any]) -> list[tuple[str, Any]]:
    rows = [(k, rep[k]) for k in ("T_m_N", "L_c", "F_m_h_N", "F_m_z_N", "F_z_centre_N", "tau_m_Nm", "L1", "L2", "L3",
                                  "omega_max_rad_s")]
    for section in ("disturbance", "tube", "tightened", "nmpc", "terminal"):
        rows += [(f"{section}.{k}", v) for k, v in rep[section].items()]
    return rows


def print_report(rep: dict[str, Any], out: Any = None) -> None:
    """Human-readable table: ours | paper (to ``out``, default stdout)."""
    out = sys.stdout if out is None else out
    paper = rep["paper"]
    w = out.write
    w(f"MAVTS model report: {rep['config']}\n")
    for key in ("m_t_kg", "M_t_kg_m2", "w_c_m", "vehicle_positions_m", "l_m", "B"):
        w(f"{key}:\n{_fmt(rep[key])}\n" if isinstance(rep[key], list) else f"{key}: {_fmt(rep[key])}\n")
    w(f"{'quantity':38s} {'ours':>16s} {'paper':>12s}\n")
    for k, v in _rows(rep):
        w(f"{k:38s} {_fmt(v):>16s} {_fmt(paper_value(rep, k)):>12s}\n")
    w("(nmpc.tilt_cos_band is the band the NMPC imposes on the nominal; tightened.tilt_cos_band_tube_policy is "
      "the tube module's tilt_margin_fraction policy, used only without mpc.options.tilt_margin)\n")
    worst = rep["tube_worst_case"]
    for name, case in worst["cases"].items():
        w(f"tube_worst_case {name} (Delta_R {case['delta_R']:.4g}, b_0t {case['b_0t_m_s2']:.4g}, "
          f"b_0r {case['b_0r_rad_s2']:.4g}): "
          + (", ".join(f"{k} {v:.4g}" for k, v in case["radii"].items()) if case["feasible"] else
             f"infeasible: {case['failing_condition']} margin {case['margin']:.4g}, needs {case['needed']}") + "\n")
    it = rep["input_tightening"]
    w(f"input_tightening: complete {it['complete']}, exact (44) empty {it['exact_empty']} (Delta_F "
      f"{it['delta_F_N']:.4g} N vs room {it['force_room_N']:.4g} N, Delta_tau {it['delta_tau_Nm']:.4g} vs "
      f"{it['torque_room_Nm']:.4g} N m); capped sets keep {it['remaining_fraction_force']:.3g} of S5, "
      f"{it['remaining_fraction_torque']:.3g} of S7 (volume)\n")
    if "tau_m_of_paper_S5_in_our_check_Nm" in paper:
        w(f"(the paper's S5 (35 N, 42 N, centre m_t g) admits tau_m <= "
          f"{paper['tau_m_of_paper_S5_in_our_check_Nm']:.4g} N m by our support-function check; paper 15.2)\n")


def _cell(value: Any, fmt: str = ".4g") -> str:
    """A value as a Markdown table cell: 4 significant digits (``fmt``), bands as [lo, hi]."""
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:{fmt}}"
    matrix = np.asarray(value) if isinstance(value, list) else None
    if matrix is not None and matrix.ndim == 2 and matrix.shape[0] == matrix.shape[1] \
            and np.allclose(matrix, np.diag(np.diag(matrix))):
        return "diag(" + ", ".join(_cell(float(v), fmt) for v in np.diag(matrix)) + ")"
    if isinstance(value, list) and all(isinstance(v, (int, float)) for v in value):
        return "[" + ", ".join(_cell(float(v), fmt) for v in value) + "]"
    return str(value)


def markdown_table(rep: dict[str, Any], keys: list[str] | tuple[str, ...] | None = None) -> str:
    """The report's figures at ``keys`` (default: every labelled one) as a Markdown table.

    Raises
    ------
    KeyError
        For a key the report or ``LABELS`` does not have.
    """
    keys = [k for k in LABELS if _has(rep, k)] if keys is None else list(keys)
    lines = [f"| {rep['config']} | key | ours | paper |", "| --- | --- | --- | --- |"]
    for key in keys:
        if key not in LABELS:
            raise KeyError(f"no label for '{key}'; add it to model_report.LABELS")
        label, unit = LABELS[key]
        value, paper = lookup(rep, key), paper_value(rep, key)
        suffix = f" {unit}" if unit else ""
        shown_paper = _cell(paper, "g") + suffix if paper != "" else "—"
        lines.append(f"| {label} | `{key}` | {_cell(value)}{suffix} | {shown_paper} |")
    return "\n".join(lines) + "\n"


def _has(rep: dict[str, Any], key: str) -> bool:
    try:
        lookup(rep, key)
    except KeyError:
        return False
    return True


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see module docstring)."""
    parser = argparse.ArgumentParser(prog="mavts model", description=__doc__.splitlines()[0])
    parser.add_argument("--config", required=True, help="airframe name (paper_6quad, prototype_3quad) or YAML path")
    parser.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    parser.add_argument("--markdown", action="store_true", help="print the figures as a Markdown table instead")
    parser.add_argument("--failed-vehicle", metavar="K", help="also the sets left when vehicle K (or 'all') fails")
    parser.add_argument("--measured-delta-r", type=float, metavar="DR",
                        help="also the worst-case tube with this measured Delta_R (e.g. a campaign's p99)")
    args = parser.parse_args(argv)
    try:
        if args.measured_delta_r is not None and not 0.0 <= args.measured_delta_r < 2.0:
            raise ValueError(f"--measured-delta-r = {args.measured_delta_r} must be in [0, 2)")
        rep = build_report(args.config, args.measured_delta_r)
        if args.failed_vehicle is not None:
            from mavts_controller.tools import vehicle_loss_report
            rep["vehicle_loss"] = vehicle_loss_report.build(args.config, args.failed_vehicle)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if args.markdown:
        print(markdown_table(rep), end="")
    else:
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

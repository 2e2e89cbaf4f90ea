"""Tables of the docs' ``campaign`` and ``guarantee`` generated blocks (``doc_blocks``).

``campaign FILE``: per T_a of a campaign's ``summary.json`` (``mavts_plant.study.campaign``),
trials, stable, all constraints held and every tube excursion (worst and p99 over the trials).

``record FILE``: per T_a of a campaign's ``summary.json``, the counts next to the paper's record, the worst
clearance, final errors, constraint margins and Lemma 3's Δ_R, and the campaign's wall time.

``guarantee CONFIG FILE``: the design tube, the worst-case tube of Prop. 2 (5.1.1's bounds,
Δ_R of Prop. 1 and the campaign's measured per-vehicle p99) and the tube measured over the
campaign (p99 and max over its trials of each trial's largest excursion, as ratio and in the
tube's units) side by side, plus the input side of Remark 2.
"""
from __future__ import annotations

import re
from typing import Any

from mavts_controller.tools import model_report

# (label, campaign key, design-tube key of the model report, unit)
TUBES = (
    ("attitude θ̃ = ‖log(R̄0ᵀR0)‖", "max_attitude_tube_excursion_ratio", "attitude_angle_rad", "rad"),
    ("position ‖p̃‖", "max_tube_excursion_ratio", "position_m", "m"),
    ("velocity ‖ṽ‖", "max_velocity_tube_excursion_ratio", "velocity_m_s", "m/s"),
    ("rate ‖ω0 − R0ᵀR̄0ω̄0‖", "max_angular_velocity_tube_excursion_ratio", "angular_velocity_rad_s", "rad/s"),
)
INPUT_KEYS = ("wrench_outside_admissible_fraction", "max_wrench_outside_admissible.force_N",
              "max_wrench_outside_admissible.torque_Nm")


def _g(value: Any, fmt: str = ".3g") -> str:
    return "n/a" if value is None else format(value, fmt)


def _over_rows(rows: list[dict[str, Any]], key: str) -> float | None:
    values = [r.get(key) for r in rows if r.get(key) is not None]
    return max(values) if values else None


def campaign_table(summary: dict[str, Any]) -> str:
    """Per-T_a rows of a campaign summary: counts and every tube's worst (p99) ratio."""
    head = ["T_a [s]", "trials", "stable", "all constraints"] + [t[0].split(" ")[0] for t in TUBES] + \
        ["u_0,d outside U_w: ticks", "max [N / N m]"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in summary["rows"] + summary.get("sweep_rows", []):
        cells = [f"{r['actuator_time_constant_s']:.3f}", str(r["trials"]), str(r["stable"]),
                 str(r["constraints_fulfilled"])]
        cells += [f"{_g(r.get('worst_' + key), '.2f')} ({_g(r.get('p99_' + key), '.2f')})" for _, key, _, _ in TUBES]
        cells.append(f"{_g(r.get('worst_' + INPUT_KEYS[0]), '.3f')} ({_g(r.get('p99_' + INPUT_KEYS[0]), '.3f')})")
        cells.append(f"{_g(r.get('worst_' + INPUT_KEYS[1]), '.2f')} / {_g(r.get('worst_' + INPUT_KEYS[2]), '.2f')}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n\nRatios: worst over the trials (p99 over the trials); > 1 leaves the tube.\n"


PAPER_RECORD = "50 / 50"
"""The paper's record at every T_a of 5.1.2 (Fig. 17): stable / every constraint held, of 50 trials."""
PAPER_ACTUATOR_TAUS_S = (0.021, 0.041, 0.051, 0.061, 0.07)
"""The T_a of the paper's campaign [s]."""


def _workers(summary: dict[str, Any]) -> int | None:
    """The campaign's worker count: ``workers``, or the ``cluster`` description's "(N workers)"."""
    if summary.get("workers") is not None:
        return int(summary["workers"])
    found = re.search(r"\((\d+) workers?\)", str(summary.get("cluster", "")))
    return int(found.group(1)) if found else None


def record_table(summary: dict[str, Any]) -> str:
    """Per-T_a rows of a campaign summary against the paper's record: counts, worst clearance, final errors,
    margins (negative: violated), overshoot and Lemma 3's Δ_R; then what the campaign ran on and its wall time."""
    rows = summary["rows"] + summary.get("sweep_rows", [])
    with_set = any(r.get("set") for r in rows)  # a --set campaign: which values each row flew
    # the record is the tube-MPC's on 5.1.1's scenario, at the paper's five T_a
    paper = summary.get("controller", "tube_mpc") == "tube_mpc" and summary.get("scenario") == "paper"
    head = (["set"] if with_set else []) + ["T_a [s]"] + (["paper: stable / all constraints"] if paper else []) + [
        "trials", "stable", "all constraints",
        "worst clearance [m]", "worst final ‖p−p_d‖ [m]", "worst final ‖e_R‖ [rad]", "worst tilt / joint margin",
        "worst overshoot [m]", "Δ_R p99 (worst)"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        margins = r.get("worst_margins") or {}
        values = ", ".join(f"{name.split('.')[-1]} {value:g}" if isinstance(value, (int, float)) else
                           f"{name.split('.')[-1]} {value}" for name, value in (r.get("set") or {}).items())
        cells = ([values or "-"] if with_set else []) + [f"{r['actuator_time_constant_s']:.3f}"] + (
                 [PAPER_RECORD if r["actuator_time_constant_s"] in PAPER_ACTUATOR_TAUS_S else "—"] if paper else []) + [
                 str(r["trials"]), str(r["stable"]),
                 str(r["constraints_fulfilled"]), _g(r.get("worst_min_obstacle_clearance_m"), ".3f"),
                 _g(r.get("worst_final_position_error_m"), ".3f"), _g(r.get("worst_final_attitude_error_rad"), ".3f"),
                 f"{_g(margins.get('load_tilt'), '+.5f')} / {_g(margins.get('joint_range'), '+.4f')}",
                 _g(r.get("worst_position_overshoot_m"), ".3f"),
                 _g((r.get("attitude_tracking") or {}).get("worst_delta_R_p99"), ".3f")]
        lines.append("| " + " | ".join(cells) + " |")
    trials = sum(r["trials"] for r in rows)
    seeds = summary.get("seeds") or ["?", "?"]
    wall = summary.get("wall_time_s")
    workers = _workers(summary)
    per_trial = "" if wall is None or not trials or workers is None else \
        f" ({wall * workers / trials:.2f} s per trial and worker)"
    tracking = [r.get("attitude_tracking") or {} for r in summary["rows"]]

    def worst(key: str) -> str:
        return _g(max((t[key] for t in tracking if t.get(key) is not None), default=None), ".3g")

    lemma3 = (f"Lemma 3's quantities, worst over these trials (`metrics.json` `attitude_tracking`): per-vehicle "
              f"‖(R_i − R̄_i)e3‖ p99 {_g(measured_delta_R(summary), '.3g')}, max {worst('worst_delta_R_max')}; force error "
              f"‖Σ(Υ_i − Ῡ_i)‖ averaged over the position loop's time constant up to "
              f"{worst('worst_force_error_window_max_N')} N (Δ_R-equivalent {worst('worst_delta_R_equivalent_force')}), "
              f"torque error over the attitude loop's up to {worst('worst_torque_error_window_max_Nm')} N m "
              f"(Δ_R-equivalent {worst('worst_delta_R_equivalent_torque')}); the tube is designed for Δ_R "
              f"{worst('delta_R_configured')}.")
    swept = "" if not summary.get("sweep_rows") else (
        f" The sweep's first T_a with a trial not stable: {_g(summary.get('first_unstable_actuator_time_constant_s'), 'g')}"
        f" s (paper: {summary.get('paper_first_unstable_actuator_time_constant_s', 'n/a')}).")
    return ("\n".join(lines) + f"\n\n{trials} trials (seeds {seeds[0]}-{seeds[1]} per T_a, scenario "
            f"{summary.get('scenario')}, {_g(workers, 'd')} workers): wall time {_g(wall, '.0f')} s{per_trial}.{swept}\n"
            f"\n{lemma3}\n")


def compare_table(comparison: dict[str, Any]) -> str:
    """``scripts/mavts compare``'s ``compare.json``: one column per controller, the same seed and scenario."""
    names = list(comparison["runs"])
    runs = [comparison["runs"][name] for name in names]

    def margins(m: dict[str, Any]) -> str:
        return " / ".join(_g(m["constraints"][k]["min_margin"], "+.3f")
                          for k in ("load_tilt", "joint_range", "thrust", "angular_rate"))
    rows = [("stable / constraints fulfilled", lambda m: f"{m['stable']} / {m['constraints_fulfilled']}"),
            ("min obstacle clearance [m]", lambda m: _g(m["min_obstacle_clearance_m"], ".3f")),
            ("position overshoot [m]", lambda m: _g(m["position_overshoot_m"], ".3f")),
            ("final ‖p − p_d‖ [m], ‖log(R_dᵀR0)‖ [rad]",
             lambda m: f"{_g(m['final_position_error_m'], '.3f')}, {_g(m['final_attitude_error_rad'], '.3f')}"),
            ("max tube excursion ratio", lambda m: _g(m.get("max_tube_excursion_ratio"), ".2f")),
            ("margins tilt / joint / thrust / rate", margins)]
    lines = ["|  | " + " | ".join(names) + " |", "|" + " --- |" * (len(names) + 1)]
    lines += ["| " + label + " | " + " | ".join(cell(m) for m in runs) + " |" for label, cell in rows]
    return "\n".join(lines) + (f"\n\nScenario {comparison['scenario']}, seed {comparison['seed']}, T_a "
                                f"{_g(runs[0].get('actuator_time_constant_s'), 'g')} s.\n")


def measured_delta_R(summary: dict[str, Any]) -> float | None:
    """The campaign's worst per-vehicle p99 of ‖(R_i − R̄_i)e3‖ (Lemma 3) over its rows."""
    values = [(r.get("attitude_tracking") or {}).get("worst_delta_R_p99") for r in summary["rows"]]
    values = [v for v in values if v is not None]
    return max(values) if values else None


def _worst_cell(case: dict[str, Any], key: str) -> str:
    if case["feasible"]:
        return _g(case["radii"][key], ".4g")
    return "none"


def _why(case: dict[str, Any]) -> str:
    if case["feasible"]:
        return "exists"
    needed = ", ".join(f"{k[:-4]} ≥ {v:.4g}" if k.endswith("_min") else f"{k[:-4]} ≤ {v:.4g}"
                       for k, v in case["needed"].items())
    return (f"{case['failing_condition']} fails by {-case['margin']:.4g} ({needed}; every condition: "
            f"k2 ≥ {case['k2_min_all_conditions']:.4g}, now {case['k2']:.4g})")


def guarantee_table(config: str, summary: dict[str, Any]) -> str:
    """Design, worst-case and measured tube side by side (module docstring)."""
    dR = measured_delta_R(summary)
    rep = model_report.build_report(config, dR)
    cases = rep["tube_worst_case"]["cases"]
    prop1, measured = cases["prop1_delta_R"], cases.get("measured_delta_R")
    rows = summary["rows"]
    head = ["tube", "design (effective bounds)", f"worst case, Δ_R {prop1['delta_R']:.3g} (Prop. 1)",
            f"worst case, Δ_R {_g(dR)} (measured p99)", "measured ratio p99 / max", "measured p99 / max"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for label, key, radius_key, unit in TUBES:
        radius = rep["tube"][radius_key]
        p99, worst = _over_rows(rows, "p99_" + key), _over_rows(rows, "worst_" + key)
        absolute = "n/a" if worst is None else f"{p99 * radius:.3g} / {worst * radius:.3g} {unit}"
        lines.append(f"| {label} [{unit}] | {radius:.4g} | {_worst_cell(prop1, radius_key)} | "
                     f"{'n/a' if measured is None else _worst_cell(measured, radius_key)} | "
                     f"{_g(p99, '.2f')} / {_g(worst, '.2f')} | {absolute} |")
    it = rep["input_tightening"]
    frac = (_over_rows(rows, "p99_" + INPUT_KEYS[0]), _over_rows(rows, "worst_" + INPUT_KEYS[0]))
    lines.append(f"| input: u_0,d in U_w (Remark 2) | Δ_F {it['delta_F_N']:.3g} N, Δ_τ {it['delta_tau_Nm']:.3g} N m "
                 f"(room {it['force_room_N']:.3g} N, {it['torque_room_Nm']:.3g} N m) | | | "
                 f"ticks outside {_g(frac[0], '.3f')} / {_g(frac[1], '.3f')} | "
                 f"{_g(_over_rows(rows, 'worst_' + INPUT_KEYS[1]), '.3g')} N / "
                 f"{_g(_over_rows(rows, 'worst_' + INPUT_KEYS[2]), '.3g')} N m outside |")
    trials = sum(r["trials"] for r in rows)
    text = "\n".join(lines) + "\n\n"
    text += f"Worst-case tube with Prop. 1's Δ_R: {_why(prop1)}."
    if measured is not None:
        text += f" With the measured Δ_R: {_why(measured)}."
    text += (f" Measured: {trials} trials ({summary['trials_per_tau']} per T_a, seeds {summary['seeds'][0]}-"
             f"{summary['seeds'][1]}, scenario {summary['scenario']}): of each trial's largest excursion, the p99 "
             f"over the trials of a T_a (the largest over the T_a) and the max over all trials; the capped (44) "
             f"keeps {it['remaining_fraction_force']:.3g} of S5 and "
             f"{it['remaining_fraction_torque']:.3g} of S7 (volume).\n")
    return text

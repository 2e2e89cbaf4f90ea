"""Tables of the docs' ``campaign`` and ``guarantee`` generated blocks (``doc_blocks``).

``campaign FILE``: per T_a of a campaign's ``summary.json`` (``mavts_plant.study.campaign``),
trials, stable, all constraints held and every tube excursion (worst and p99 over the trials).

``guarantee CONFIG FILE``: the design tube, the worst-case tube of Prop. 2 (5.1.1's bounds,
Δ_R of Prop. 1 and the campaign's measured per-vehicle p99) and the tube measured over the
campaign (p99 and max over its trials of each trial's largest excursion, as ratio and in the
tube's units) side by side, plus the input side of Remark 2.
"""
from __future__ import annotations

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

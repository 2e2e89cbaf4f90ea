"""``scripts/mavts model --config NAME --failed-vehicle K|all``: the sets left after a vehicle fails.

For the healthy system and every precomputed loss case (``vehicle_loss``: vehicle K with its
rotors lost, f = 0, or with half its thrust, f = 0.5) the numbers that say what the remaining
vehicles can guarantee: U_w = S5 x S7 of Lemma 1 (F_m,h, F_m,z, tau_m), the hover force the
tilt band needs, the tube's torque radius Delta_tau against tau_m (whether the tube of
Prop. 2 fits), the nominal torque bound tau_bar_m the NMPC gets, and the terminal levels.
``markdown`` is the table of ``mavts_bringup/docs/faults.md`` (a test compares the two).
"""
from __future__ import annotations

import math
from typing import Any

from mavts_controller.airframe import build_system_model, load_airframe
from mavts_controller.mpc import configure
from mavts_controller.terminal import terminal_levels
from mavts_controller.tube import compute_tube
from mavts_controller.vehicle_loss import DEFAULT_FRACTIONS, loss_configuration
from mavts_controller.wrench_set import admissible_wrench_set


def _row(case: str, ws: Any, tube: Any, tight: Any, eps: tuple[float, float], need: tuple[float, float],
         error: str = "") -> dict[str, Any]:
    if error:
        return {"case": case, "error": error}
    return {"case": case, "F_m_h_N": ws.F_m_h_N, "F_m_z_N": ws.F_m_z_N, "tau_m_Nm": ws.tau_m_Nm,
            "hover_need_h_N": need[0], "hover_need_z_N": need[1],
            "hover_in_U_w": bool(ws.F_m_h_N >= need[0] and ws.F_m_z_N >= need[1]),
            "delta_tau_Nm": tube.torque_Nm, "torque_tube_fits": bool(tube.torque_Nm <= ws.tau_m_Nm),
            "tau_bar_m_Nm": tight.tau_bar_m_Nm, "F_bar_m_h_N": tight.F_bar_m_h_N,
            "eps_r": eps[0], "eps_t": eps[1], "error": ""}


def build(config: str, failed_vehicle: str = "all") -> list[dict[str, Any]]:
    """Rows: the healthy system, then each case of the vehicle(s) named (an index or ``all``)."""
    airframe = load_airframe(config)
    model = build_system_model(airframe)
    if failed_vehicle == "all":
        vehicles = list(range(airframe.n))
    else:
        try:
            vehicles = [int(failed_vehicle)]
        except ValueError:
            raise ValueError(f"--failed-vehicle {failed_vehicle!r}: an index in [0, {airframe.n}) or 'all'") from None
        if not 0 <= vehicles[0] < airframe.n:
            raise ValueError(f"--failed-vehicle {failed_vehicle}: an index in [0, {airframe.n}) or 'all'")
    lim = airframe.limits
    mg = model.weight_N
    healthy = admissible_wrench_set(model, airframe)
    # the hover force of the whole tilt band [lo, hi]: lateral m_t g sin(theta), vertical about the centre
    need = (mg * math.sqrt(1.0 - lim.tilt_cos_min ** 2),
            max(abs(healthy.F_z_centre_N - mg * lim.tilt_cos_min), abs(healthy.F_z_centre_N - mg * lim.tilt_cos_max)))
    weights = configure.mpc_weights(airframe)
    tube = compute_tube(model, airframe, healthy)
    tight = configure.tightened_numbers(model, airframe, healthy, tube)
    rows = [_row("healthy", healthy, tube, tight, terminal_levels(model, airframe, healthy, tube, tight, weights),
                 need)]
    for k in vehicles:
        for f in DEFAULT_FRACTIONS:
            c = loss_configuration(model, airframe, weights, (), k, f, healthy)
            label = f"vehicle {k} {'lost' if f == 0.0 else f'at {f:g} T_m'}"
            rows.append(_row(label, c.wrench_set, c.tube, c.tightened, (c.eps_r, c.eps_t), need, c.error))
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    """The rows as a markdown table (units in the header)."""
    head = ("| case | F_m,h / F_m,z [N] | hover needs h / z [N] | tau_m [N m] | Delta_tau [N m] | tube fits in S7 "
            "| tau_bar_m [N m] | eps_r | eps_t |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n")
    lines = []
    for r in rows:
        if r["error"]:
            lines.append(f"| {r['case']} | no set: {r['error'].replace('|', '/')} |  |  |  |  |  |  |  |")
            continue
        lines.append(f"| {r['case']} | {r['F_m_h_N']:.2f} / {r['F_m_z_N']:.2f} | {r['hover_need_h_N']:.2f} / "
                     f"{r['hover_need_z_N']:.2f} | {r['tau_m_Nm']:.3f} | {r['delta_tau_Nm']:.3f} | "
                     f"{'yes' if r['torque_tube_fits'] else 'no'} | {r['tau_bar_m_Nm']:.3f} | {r['eps_r']:.4f} | "
                     f"{r['eps_t']:.4f} |")
    return head + "\n".join(lines) + "\n"

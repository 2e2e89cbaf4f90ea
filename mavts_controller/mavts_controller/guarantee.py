"""What Proposition 2 and (44) guarantee with worst-case bounds, beside the design tube.

The tube the controller runs with (:mod:`tube`) uses *effective* disturbance bounds
(docs/model_and_sets.md 4). This module answers the two questions a reviewer asks of
that design:

* **Worst-case tube.** Prop. 2 with the bounds Section 5.1.1 actually states: every
  component of d_0,t, d_0,r, d_i,t, d_i,r uniform in [-b, b], b = 1 (``PAPER_UNIFORM_BOUND``),
  so ``|d_0,t| <= sqrt(3) b`` and ``|d_0,r| <= sqrt(3) b``; the vehicles' translational
  d_i,t of (2a) acts on the joints as the forces ``m_i R_i d_i,t`` and adds
  ``n m_i sqrt(3) b / m_t`` to b_0t and ``|M_t^-1| sum_i |l_i| m_i sqrt(3) b`` to b_0r. Δ_R
  is taken from Prop. 1 (what the inner loop guarantees) and, where given, from a
  measurement. Either the radii, or the first gain condition that fails with its
  margin and the gain that would satisfy it (:class:`tube.Prop2ConditionError`).
* **Input tightening (44).** ``S5 ⊖ B(Δ_F)``, ``S7 ⊖ B(Δ_τ)`` is empty when Δ_F exceeds
  the smaller half-size of S5 or Δ_τ exceeds τ_m; the controller then takes off the
  capped amounts (``tightening`` of the airframe). Reported: the volume fraction of U_w
  the capped tightening leaves and what the exact tightening would need. ``Δ_F`` is
  ``|k3 h_p + k4 h_v|_1 W`` and that L1 norm is at least the loop's DC gain m_t (the
  feedback must cancel a constant disturbance force), so no choice of k3, k4 brings Δ_F
  below ``m_t W``.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from mavts_controller.airframe import Airframe, SystemModel
from mavts_controller.lipschitz import lipschitz_L1
from mavts_controller.tube import (Prop2ConditionError, TightenedSets, TubeAnalysis, TubeRadii, disturbance_budget,
                                   tube_analysis)
from mavts_controller.wrench_set import WrenchSet

PAPER_UNIFORM_BOUND = 1.0
"""Section 5.1.1: ``d_i ~ U(-1, 1)``, ``d_0,t ~ U(-1, 1)``, ``d_0,r ~ U(-1, 1)`` per component (PAPER-NOTES 8)."""


def worst_case_bounds(model: SystemModel, airframe: Airframe,
                      per_component: float = PAPER_UNIFORM_BOUND) -> dict[str, float]:
    """(9) for uniform disturbances of bound ``per_component`` on every channel (module docstring).

    Returns ``b_0t_m_s2``, ``b_0r_rad_s2`` and their parts: the load's own
    (``load_*``) and the vehicles' translational d_i,t through the joints (``vehicles_*``).
    """
    norm = math.sqrt(3.0) * per_component
    m_i = airframe.vehicle.mass_kg
    arm_sum_m = float(np.sum(np.linalg.norm(model.l_m, axis=1)))
    vehicles_t = model.n * m_i * norm / model.m_t_kg
    vehicles_r = float(np.linalg.norm(model.M_t_inv, 2)) * arm_sum_m * m_i * norm
    return {"per_component": per_component, "load_t_m_s2": norm, "load_r_rad_s2": norm,
            "vehicles_t_m_s2": vehicles_t, "vehicles_r_rad_s2": vehicles_r,
            "b_0t_m_s2": norm + vehicles_t, "b_0r_rad_s2": norm + vehicles_r}


def _radii(r: TubeRadii) -> dict[str, float]:
    return {"attitude_error": r.attitude_error, "attitude_angle_rad": r.attitude_angle_rad,
            "angular_velocity_rad_s": r.angular_velocity_rad_s, "position_m": r.position_m,
            "velocity_m_s": r.velocity_m_s, "force_N": r.force_N, "torque_Nm": r.torque_Nm}


def tube_case(model: SystemModel, airframe: Airframe, wrench_set: WrenchSet, b_0t_m_s2: float,
              b_0r_rad_s2: float, delta_R: float) -> dict[str, Any]:
    """Prop. 2 with these bounds and the airframe's gains: radii, or the failing condition.

    A failing case also gives ``k2_min_all_conditions``: the rotational gain for which every
    condition holds with k1 as is. The rate tube ``2 b_r / beta2 < omega_max`` needs
    ``k2 > lambda_max(M_t) (2 b_r / omega_max + L1)``; it implies beta2 > 0 and E_w < omega_max / 2,
    so beta1 = k1 - E_w > 0 follows when ``k1 >= omega_max / 2`` (``k1_suffices``).
    """
    bounds = replace(airframe.disturbance_bounds, b_0t_m_s2=b_0t_m_s2, b_0r_rad_s2=b_0r_rad_s2,
                     attitude_tracking_delta_R=min(delta_R, 1.999))
    worst = replace(airframe, disturbance_bounds=bounds)
    case: dict[str, Any] = {"delta_R": delta_R, "b_0t_m_s2": b_0t_m_s2, "b_0r_rad_s2": b_0r_rad_s2}
    try:
        analysis = tube_analysis(model, worst, wrench_set)
    except Prop2ConditionError as exc:
        omega_m = airframe.limits.omega_max_rad_s
        b_r = disturbance_budget(model, worst).b_r_rad_s2
        lam_max = float(np.linalg.eigvalsh(model.M_t_kg_m2)[-1])
        k2_all = lam_max * (2.0 * b_r / omega_m + lipschitz_L1(model.M_t_kg_m2, omega_m))
        return {**case, "feasible": False, "failing_condition": exc.condition, "value": exc.value,
                "bound": exc.bound, "margin": exc.margin, "needed": dict(exc.needed), "message": str(exc),
                "b_r_rad_s2": b_r, "k2": airframe.gains.k2, "k2_min_all_conditions": k2_all,
                "k1_suffices": bool(airframe.gains.k1 >= omega_m / 2.0)}
    return {**case, "feasible": True, "radii": _radii(analysis.radii)}


def tube_worst_case(model: SystemModel, airframe: Airframe, wrench_set: WrenchSet, delta_R_prop1: float,
                    measured_delta_R: float | None = None) -> dict[str, Any]:
    """The worst-case tube (module docstring): the Prop. 1 case at the top level, every case under ``cases``.

    ``cases``: ``prop1_delta_R`` (Δ_R of Prop. 1), ``measured_delta_R`` (when given: e.g. the
    campaign's per-vehicle p99), ``configured_delta_R`` (the airframe's Δ_R: the disturbance
    bounds alone made worst case).
    """
    bounds = worst_case_bounds(model, airframe)
    deltas = {"prop1_delta_R": delta_R_prop1, "configured_delta_R":
              airframe.disturbance_bounds.attitude_tracking_delta_R}
    if measured_delta_R is not None:
        deltas["measured_delta_R"] = float(measured_delta_R)
    cases = {name: tube_case(model, airframe, wrench_set, bounds["b_0t_m_s2"], bounds["b_0r_rad_s2"], dR)
             for name, dR in deltas.items()}
    return {**cases["prop1_delta_R"], "bounds": bounds, "cases": cases}


def input_tightening(model: SystemModel, wrench_set: WrenchSet, analysis: TubeAnalysis,
                     tightened: TightenedSets) -> dict[str, Any]:
    """(44) as derived and as capped (module docstring). Fractions are of the sets' volumes."""
    ws, r = wrench_set, analysis.radii
    dF, dtau = tightened.force_tightening_N, tightened.torque_tightening_Nm
    force_room, torque_room = min(ws.F_m_h_N, ws.F_m_z_N), ws.tau_m_Nm
    W = analysis.translational_disturbance_m_s2
    return {
        "complete": bool(tightened.input_tightening_complete),
        "remaining_fraction_force": ((ws.F_m_h_N - dF) / ws.F_m_h_N) ** 2 * ((ws.F_m_z_N - dF) / ws.F_m_z_N),
        "remaining_fraction_torque": ((ws.tau_m_Nm - dtau) / ws.tau_m_Nm) ** 3,
        "force_taken_N": dF,
        "torque_taken_Nm": dtau,
        "exact_empty": bool(r.force_N >= force_room or r.torque_Nm >= torque_room),
        "delta_F_N": r.force_N,
        "force_room_N": force_room,
        "delta_tau_Nm": r.torque_Nm,
        "torque_room_Nm": torque_room,
        # what would make the exact (44) non-empty, all else unchanged
        "translational_budget_W_m_s2": W,
        "W_max_these_gains_m_s2": force_room / analysis.l1_force,
        "delta_F_lower_bound_any_k3_k4_N": model.m_t_kg * W,
        "W_max_any_k3_k4_m_s2": force_room / model.m_t_kg,
        "F_m_z_needed_N": r.force_N,
        "torque_scale_needed": torque_room / r.torque_Nm,
    }

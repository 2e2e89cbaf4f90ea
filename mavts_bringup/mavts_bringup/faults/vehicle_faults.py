"""Fault rows: one vehicle of ``paper_6quad`` fails in flight (offline simulator, ``vehicle_run``).

Vehicle 1 is a corner of the 2 x 3 grid: losing it leaves the smallest torque radius of all
single losses (``scripts/mavts model --config paper_6quad --failed-vehicle all``), so these
rows are the worst case of their kind.
"""
from __future__ import annotations

import math
from functools import partial

from mavts_bringup.faults.model import FaultCase, FaultContext, FaultResult
from mavts_bringup.faults.vehicle_run import DETECTION_BOUND_S, FAIL_AT_S, VehicleRun, run_failed_vehicle

FAILED_VEHICLE = 1
TEST = "test/test_faults_vehicle.py::test_vehicle_rows_hold"


def judge(name: str, run: VehicleRun) -> FaultResult:
    """The row's result from what the run recorded (see ``VehicleRun``)."""
    f = run.thrust_fraction
    injected = math.isfinite(run.injected_t_s) and abs(run.rotor_scale_after - math.sqrt(f)) < 1e-12
    detected = run.detected_vehicle == run.vehicle
    after = run.detected_t_s - run.injected_t_s if detected and injected else None
    landed = math.isfinite(run.landed_t_s)
    behaviour = bool(detected and after is not None and after <= DETECTION_BOUND_S and run.switched_fraction == f
                     and math.isfinite(run.hold_reached_t_s) and landed and not run.failure
                     and not run.other_failures and run.solver_built_once
                     and run.min_clearance_m > 0.0 and run.margins["angular_rate_rad_s"] > 0.0)
    lo, hi = run.tilt_cos_range
    what = "rotors lost" if f == 0.0 else f"left {f:g} of its thrust"
    if run.failure:
        detail = f"vehicle {run.vehicle} {what} at {run.injected_t_s:.2f} s; {run.failure}"
    elif not detected:
        detail = f"vehicle {run.vehicle} {what} at {run.injected_t_s:.2f} s; not detected"
    else:
        detail = (f"vehicle {run.vehicle} {what} at {run.injected_t_s:.2f} s: detected after {after:.3f} s "
                  f"(capacity {run.capacity:.2f}), case f = {run.switched_fraction:g} switched in "
                  f"{1e3 * run.switch_s:.2f} ms, no rebuild; at rest at the hold {run.hold_reached_t_s:.2f} s, "
                  f"landed {run.landed_t_s:.2f} s; tilt {lo:.3f}..{hi:.3f} (band margin "
                  f"{run.margins['tilt_band']:+.4f}), joint cones of the others {run.margins['joint_range']:+.4f}, "
                  f"|w| <= {run.max_rate_rad_s:.2f} rad/s, U_w projection in {run.allocation_infeasible_ticks} ticks")
        if run.other_failures:
            detail += f"; also reported: {run.other_failures}"
    return FaultResult(name=name, category="vehicle", injected=injected, detected=detected,
                       detection_time_s=after, behaviour_held=behaviour, recovered=landed,
                       min_obstacle_clearance_m=run.min_clearance_m, lost=None, margins=dict(run.margins),
                       detail=detail, seed=run.seed)


def _run(name: str, thrust_fraction: float, ctx: FaultContext) -> FaultResult:
    run = run_failed_vehicle(FAILED_VEHICLE, thrust_fraction, ctx.seed, ctx.out_dir)
    return judge(name, run)


_REACTION = ("controller: U_w, tube, tightened sets and allocator of the precomputed case (Lemma 1 for the "
             "remaining thrust sets) set through the NMPC's parameters, no rebuild; operator: hold at the "
             "current position, then land; obstacle clearance and the rate bound held, tilt band and joint "
             "cones reported")

CASES: tuple[FaultCase, ...] = (
    FaultCase(
        name="vehicle_rotors_lost", category="vehicle",
        fault=f"`paper_6quad` vehicle {FAILED_VEHICLE} (a corner) loses its four rotors at t = {FAIL_AT_S:g} s "
              "(plant motor failure, thrust to zero)",
        detection=f"controller: reported thrust falls short of the lagged command, 20 % for 3 ticks; "
                  f"within {DETECTION_BOUND_S:g} s",
        reaction=_REACTION, recovery="landing at the current horizontal position (safe end state)",
        test=TEST, run=partial(_run, "vehicle_rotors_lost", 0.0)),
    FaultCase(
        name="vehicle_half_thrust", category="vehicle",
        fault=f"`paper_6quad` vehicle {FAILED_VEHICLE} keeps half its thrust from t = {FAIL_AT_S:g} s "
              "(each motor at sqrt(0.5) of its speed)",
        detection=f"as for lost rotors; capacity about 0.65 selects the T_m/2 case; within {DETECTION_BOUND_S:g} s",
        reaction=_REACTION + "; the weakened vehicle's thrust command is divided by 0.5",
        recovery="landing at the current horizontal position (safe end state)",
        test=TEST, run=partial(_run, "vehicle_half_thrust", 0.5)),
)

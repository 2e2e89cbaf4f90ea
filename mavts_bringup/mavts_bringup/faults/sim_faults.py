"""Fault rows of the solver, the load-state sensor and the disturbance.

The solver and gust rows run the offline simulator (the ROS graph adds nothing to a solve or a gust):
``paper_6quad`` on the ``short`` scenario, the injectors of :mod:`.sim_harness` from outside, and the
verdict from the controller's own diagnostics. The worker row drives the NMPC worker process
(:mod:`.sim_worker`); the sensor rows feed the controller node through a message injector
(:mod:`.sim_sensor`).
"""
from __future__ import annotations

from typing import Any

from mavts_bringup.faults import sim_sensor, sim_worker
from mavts_bringup.faults.model import FaultCase, FaultContext, FaultResult
from mavts_bringup.faults.sim_harness import FaultySolver, Gust, offline_run, setpoints_in_bounds, window_margins

FAULT_START_S = 2.0
"""Injection start [s]: on the MPC grid, after the first plans (the load is moving to the goal)."""
FAULT_SOLVES = 10
"""Faulty solves in a row: more than the horizon (7), so both fallbacks show (shifted, then terminal)."""
SAMPLE_S = 0.1
DETECTION_BOUND_S = SAMPLE_S
"""A faulty solve is reported in the diagnostics of the tick that made it: at most one MPC sample after
the injection starts (the next solve)."""
RECOVERY_BOUND_S = SAMPLE_S
"""The first solve after the fault is the NMPC's own again (fallback none): within one sample."""
GUST_START_S, GUST_DURATION_S, GUST_FACTOR = 2.0, 1.0, 3.0
GUST_DETECTION_BOUND_S = GUST_DURATION_S
"""The excursion must be reported while the gust blows (it is the gust's effect, not a late one)."""
GUST_RETURN_BOUND_S = 3.0
"""Back inside the tube within 3 s of the gust's end: about three times the slowest tube time constant
(the attitude loop, k_R of the airframe) to decay an excursion of a few tube radii."""

EXPECTED_STATUS = {"failure": "injected_failure", "nan": "non_finite_solution", "overrun": "overrun"}


def _solver_row(name: str, fault: str, ctx: FaultContext) -> FaultResult:
    injector: dict[str, FaultySolver] = {}

    def wrap(controller: Any) -> None:
        mpc = controller.mpc
        injector["solver"] = mpc.backend = FaultySolver(mpc.backend, mpc.config.budget_s + 0.02)

    end_s = FAULT_START_S + FAULT_SOLVES * SAMPLE_S

    def arm(t_s: float) -> None:
        injector["solver"].fault = fault if FAULT_START_S - 1e-9 <= t_s < end_s - 1e-9 else None

    result, rec, airframe = offline_run(ctx.seed, before_step=arm, wrap_controller=wrap)
    ticks = rec.ticks
    solves = [t for t in ticks if abs(t.diagnostics.mpc_t_s - t.t_s) < 1e-9]
    during = [t for t in solves if FAULT_START_S - 1e-9 <= t.t_s < end_s - 1e-9]
    after = [t for t in solves if t.t_s >= end_s - 1e-9]
    reported = [t for t in during if not t.diagnostics.mpc_success
                and t.diagnostics.mpc_status == EXPECTED_STATUS[fault]]
    detection = reported[0].t_s - FAULT_START_S if reported else None
    horizon = rec.controller.mpc.layout.horizon_steps
    expected = ["shifted_previous"] * (horizon - 1) + ["terminal_controller"] * (len(during) - horizon + 1)
    fallbacks = [t.diagnostics.fallback for t in during]
    in_bounds, why = setpoints_in_bounds(ticks, float(airframe.vehicle.max_thrust_N))
    window = [t for t in ticks if FAULT_START_S - 1e-9 <= t.t_s < end_s + 1.0]
    margins = window_margins(window)
    recovered_at = next((t.t_s for t in after if t.diagnostics.fallback == "none" and t.diagnostics.mpc_success), None)
    inside_again = next((t.t_s for t in ticks if t.t_s >= end_s and t.diagnostics.inside_tube), None)
    held = (len(during) == FAULT_SOLVES and len(reported) == FAULT_SOLVES and fallbacks == expected and in_bounds
            and not result.diverged and margins["nominal_input_N"] >= -1e-6 and margins["nominal_torque_Nm"] >= -1e-6)
    recovered = (recovered_at is not None and recovered_at - end_s <= RECOVERY_BOUND_S + 1e-9
                 and inside_again is not None)
    detail = (f"{len(reported)}/{len(during)} solves reported {EXPECTED_STATUS[fault]}; fallbacks "
              f"{fallbacks.count('shifted_previous')} shifted then {fallbacks.count('terminal_controller')} terminal"
              f" (expected {horizon - 1} then {len(during) - horizon + 1}); setpoints "
              f"{'finite and in bounds' if in_bounds else why}; NMPC again "
              f"{'-' if recovered_at is None else f'{recovered_at - end_s:.2f}'} s after, inside tube "
              f"{'-' if inside_again is None else f'{inside_again - end_s:.2f}'} s after")
    return FaultResult(name=name, category="solver", injected=injector["solver"].injected == FAULT_SOLVES,
                       detected=detection is not None and detection <= DETECTION_BOUND_S + 1e-9,
                       detection_time_s=detection, behaviour_held=held, recovered=recovered,
                       min_obstacle_clearance_m=margins["obstacle_clearance_m"], margins=margins,
                       detail=detail, seed=ctx.seed)


def run_solver_failure(ctx: FaultContext) -> FaultResult:
    return _solver_row("solver_failure", "failure", ctx)


def run_solver_nan(ctx: FaultContext) -> FaultResult:
    return _solver_row("solver_nan", "nan", ctx)


def run_solver_overrun(ctx: FaultContext) -> FaultResult:
    return _solver_row("solver_overrun", "overrun", ctx)


def run_gust(ctx: FaultContext) -> FaultResult:
    gusts: list[Gust] = []

    def wrap(source: Any) -> Gust:
        gusts.append(Gust(source, GUST_START_S, GUST_DURATION_S, GUST_FACTOR))
        return gusts[0]

    result, rec, airframe = offline_run(ctx.seed, wrap_disturbance=wrap)
    ticks = rec.ticks
    end_s = GUST_START_S + GUST_DURATION_S
    before = [t for t in ticks if 1.0 <= t.t_s < GUST_START_S]
    during = [t for t in ticks if GUST_START_S <= t.t_s < end_s]
    first_out = next((t for t in ticks if t.t_s >= GUST_START_S and not t.diagnostics.inside_tube), None)
    detection = None if first_out is None else first_out.t_s - GUST_START_S
    out_ticks = [t for t in ticks if t.t_s >= GUST_START_S and not t.diagnostics.inside_tube]
    named = all(t.diagnostics.guarantees_lost for t in out_ticks)
    position_out = [t for t in out_ticks if t.diagnostics.position_tube_ratio > 1.0]
    clearance_named = all("obstacle_clearance" in t.diagnostics.guarantees_lost for t in position_out)
    last_out = max((t.t_s for t in out_ticks), default=None)
    inside_after = [t for t in ticks if last_out is not None and t.t_s > last_out]
    returned_s = None if last_out is None or not inside_after else inside_after[0].t_s - end_s
    peak = max((max(t.diagnostics.position_tube_ratio, t.diagnostics.attitude_tube_ratio) for t in during + out_ticks),
               default=0.0)
    in_bounds, why = setpoints_in_bounds(ticks, float(airframe.vehicle.max_thrust_N))
    lost_names = sorted({n for t in out_ticks for n in t.diagnostics.guarantees_lost})
    held = (all(t.diagnostics.inside_tube for t in before) and first_out is not None and named and clearance_named
            and in_bounds and not result.diverged)
    margins = window_margins([t for t in ticks if t.t_s >= GUST_START_S]) if out_ticks else {}
    detail = (f"peak excursion {peak:.2f} x the tube; outside {len(out_ticks)} ticks, lost "
              f"{', '.join(lost_names) or 'none'}; inside again "
              f"{'-' if returned_s is None else f'{returned_s:.2f}'} s after the gust; setpoints "
              f"{'finite and in bounds' if in_bounds else why}")
    return FaultResult(name="disturbance_gust_3x", category="disturbance", injected=bool(gusts),
                       detected=detection is not None and detection <= GUST_DETECTION_BOUND_S,
                       detection_time_s=detection, behaviour_held=held,
                       recovered=returned_s is not None and returned_s <= GUST_RETURN_BOUND_S and not result.diverged,
                       min_obstacle_clearance_m=margins.get("obstacle_clearance_m"), margins=margins,
                       detail=detail, seed=ctx.seed)


_FALLBACK = ("the NMPC's fallback: the shifted previous plan for up to N - 1 = 6 solves, then the terminal "
             "controller; status names it (ControllerStatus.fallback, fallback_reason); setpoints stay finite "
             "and inside [0, T_max]")
_SOLVER_RECOVERY = "the first solve after the fault is the NMPC's own (fallback none) within one sample (0.1 s)"

CASES: tuple[FaultCase, ...] = (
    FaultCase(name="solver_failure", category="solver",
              fault="10 solves in a row fail (back end wrapped: failure status)",
              detection="the solve's diagnostics: status injected_failure, not successful; within one sample "
                        "(0.1 s)",
              reaction=_FALLBACK, recovery=_SOLVER_RECOVERY,
              test="test/test_faults_solver.py::test_solver_faults_fall_back_and_recover", run=run_solver_failure),
    FaultCase(name="solver_nan", category="solver",
              fault="10 solves in a row claim success with NaN in the solution (back end wrapped)",
              detection="status non_finite_solution within one sample (0.1 s)",
              reaction=_FALLBACK + "; no NaN reaches the plan", recovery=_SOLVER_RECOVERY,
              test="test/test_faults_solver.py::test_solver_faults_fall_back_and_recover", run=run_solver_nan),
    FaultCase(name="solver_overrun", category="solver",
              fault="10 solves in a row overrun the budget (back end spins the solving thread's CPU clock "
                    "budget + 20 ms)",
              detection="status overrun within one sample (0.1 s), on the clock the NMPC judges (CPU offline)",
              reaction=_FALLBACK, recovery=_SOLVER_RECOVERY,
              test="test/test_faults_solver.py::test_solver_faults_fall_back_and_recover", run=run_solver_overrun),
    sim_worker.CASE,
    sim_worker.NODE_CASE,
    *sim_sensor.CASES,
    FaultCase(name="disturbance_gust_3x", category="disturbance",
              fault="a steady gust at 3x the disturbance bound on every load channel for 1 s (the run's "
                    "disturbance source wrapped)",
              detection="ControlDiagnostics.inside_tube false and the tube ratios > 1, while the gust blows "
                        "(within 1 s)",
              reaction="the constraints no longer guaranteed are named (guarantees_lost: obstacle_clearance "
                       "whenever the position tube is left, load_tilt, angular_rate, input_set); setpoints "
                       "finite and in bounds",
              recovery="back inside the tube within 3 s of the gust's end",
              test="test/test_faults_disturbance.py::test_gust_is_reported_against_the_tube", run=run_gust),
)

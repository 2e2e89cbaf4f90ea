"""One vehicle of ``paper_6quad`` fails in flight: the offline closed loop of the vehicle rows.

The world is the plant of the offline simulator; the harness breaks one vehicle's rotors
through the plant's failure interface (``Plant.fail_vehicle_rotors``, like PX4 SITL's
``failure motor off``) and tells the controller nothing. The controller is the production
``TubeMpcController`` with its vehicle-loss cases derived before take-off
(``prepare_vehicle_loss``); it finds the failure in the vehicles' reported thrust. This
driver plays the operator with the production ``DecisionLogic``: on the controller's report
it holds the load where it is (a goal at the current position, in the flight attitude),
then, once the load is at rest there, lands it at the same horizontal position on the
ground (the start height).

Everything the row judges is read back from what the run recorded: the controller's
diagnostics per tick, the plant's state and the decision logic's mode.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mavts_controller.airframe import load_airframe
from mavts_controller.decision import DecisionLimits, DecisionLogic, FlightMode
from mavts_controller.decision import Obstacle as GoalObstacle
from mavts_plant.plant import commands_to_vector
from mavts_plant.scenario import load_scenario
from mavts_plant.study.controllers import build_controller
from mavts_plant.study.simulator import (SimulationSettings, build_plant, reset_at_start, start_at_first_command,
                                         start_disturbances)

AIRFRAME = "paper_6quad"
SCENARIO = "paper"
FAIL_AT_S = 2.0
"""Injection time [s]: the load climbs at about 1.8 m/s, 3.7 m below the obstacle's centre."""
DETECTION_BOUND_S = 0.1
"""Promised detection time: within one MPC sample (expected 30-50 ms, ``vehicle_health``)."""
HOLD_SETTLE_S = 1.0
"""The load must stay at rest at the hold for this long before the landing is requested [s]."""
HOLD_SPEED_M_S = 0.1
"""At rest: speed below this [m/s]."""
TIMEOUT_S = 40.0
"""Run length at most: hold plus a landing of about 1.5 m at the decision logic's lead [s]."""


@dataclass
class VehicleRun:
    """What one failed-vehicle run recorded (the row's evidence)."""

    vehicle: int
    thrust_fraction: float
    seed: int
    prepare_s: float = math.nan
    injected_t_s: float = math.nan
    rotor_scale_after: float = math.nan
    detected_t_s: float = math.nan
    detected_vehicle: int = -1
    switched_fraction: float = math.nan
    switch_s: float = math.nan
    capacity: float = math.nan
    hold_requested_t_s: float = math.nan
    hold_reached_t_s: float = math.nan
    landing_requested_t_s: float = math.nan
    landed_t_s: float = math.nan
    end_t_s: float = math.nan
    failure: str = ""
    min_clearance_m: float = math.inf
    tilt_cos_range: tuple[float, float] = (math.inf, -math.inf)
    max_rate_rad_s: float = 0.0
    max_thrust_cmd_N: float = 0.0
    allocation_infeasible_ticks: int = 0
    outside_tube_ticks: int = 0
    ticks_after_fault: int = 0
    max_healthy_shortfall: float = -math.inf
    other_failures: list = field(default_factory=list)  # (vehicle, t_s) confirmed besides the injected one
    solver_built_once: bool = False  # the NMPC's solver object and its build time unchanged over the run
    min_joint_margin: float = math.inf
    margins: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in self.__dict__.items()}


def run_failed_vehicle(vehicle: int, thrust_fraction: float, seed: int, out_dir: Path | None = None,
                       fail_at_s: float = FAIL_AT_S) -> VehicleRun:
    """Fly ``paper`` with ``paper_6quad``, fail ``vehicle`` to ``thrust_fraction`` at ``fail_at_s``."""
    airframe = load_airframe(AIRFRAME)
    scenario = load_scenario(SCENARIO)
    realised = scenario.realise(seed)
    settings = SimulationSettings(seed=seed)
    plant = build_plant(airframe, scenario, settings)
    controller = build_controller("tube_mpc", airframe, realised)
    run = VehicleRun(vehicle=vehicle, thrust_fraction=thrust_fraction, seed=seed)
    run.prepare_s = controller.prepare_vehicle_loss()
    backend, built_s = controller.mpc.backend, controller.mpc.build_seconds
    lim = controller.airframe.limits
    band = (controller.constraints.tilt_cos_min, controller.constraints.tilt_cos_max)
    obstacles = tuple(GoalObstacle(tuple(float(v) for v in c), float(r))
                      for c, r in zip(realised.obstacle_centres_m, realised.obstacle_radii_m))
    logic = DecisionLogic(DecisionLimits(tilt_cos_band=band, obstacles=obstacles), mode=FlightMode.FLIGHT,
                          ground_position_m=np.array(realised.initial_position_m),
                          ground_rotation=np.array(realised.goal_rotation))
    outcome = logic.set_goal(realised.goal_position_m, realised.goal_rotation)
    if not outcome.accepted:
        raise ValueError(f"the scenario's goal is refused: {outcome.reason}")
    operator = _Operator(logic, np.array(realised.goal_rotation))
    reset_at_start(plant, realised)
    logic.update_state(plant.load_state())
    start_at_first_command(plant, controller, realised, logic.reference(), float(airframe.vehicle.max_thrust_N))
    disturbance = start_disturbances(scenario, plant.n, seed)
    dt = settings.control_period_s
    for k in range(round(TIMEOUT_S / dt) + 1):
        t = k * dt
        if k > 0 and abs(t - fail_at_s) < 0.5 * dt:
            plant.fail_vehicle_rotors(vehicle, thrust_fraction)
            run.injected_t_s = t
            run.rotor_scale_after = float(plant.rotor_output_scales[vehicle].max())
        state = plant.load_state()
        mode = logic.update_state(state)
        if mode == FlightMode.IDLE:
            run.landed_t_s = t
            break
        try:
            out = controller.step(state, plant.vehicle_states(), logic.reference(), t)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
            run.failure = f"controller failed at t = {t:.2f} s: {exc}"
            break
        d = out.diagnostics
        healthy = np.arange(plant.n) != vehicle
        run.max_healthy_shortfall = max(run.max_healthy_shortfall,
                                        float(controller.health.shortfall_fraction[healthy].max()))
        if math.isfinite(run.injected_t_s):
            _account(run, d, out)
            # joint cones (14) of the vehicles still carrying: e3' R0' R_i e3 >= L_c
            cone = np.einsum("j,ijk,k->i", state.rotation[:, 2], plant.vehicle_rotations(), [0.0, 0.0, 1.0])
            run.min_joint_margin = min(run.min_joint_margin, float((cone[healthy] - airframe.joint_cos_min).min()))
        if d.failed_vehicle >= 0 and not math.isfinite(run.detected_t_s):
            fault = controller.vehicle_fault
            run.detected_t_s, run.detected_vehicle = d.failure_detected_t_s, d.failed_vehicle
            run.switched_fraction, run.switch_s, run.capacity = \
                d.failed_thrust_fraction, fault.switch_s, fault.capacity
        run.failure = operator.tick(run, state, t)
        if run.failure:
            break
        if not plant.state_is_finite() or plant.rotation()[2, 2] < 0.5:
            run.failure = f"load lost at t = {t:.2f} s"
            break
        plant.advance(commands_to_vector(out.commands), disturbance.at(t))
    run.end_t_s = t
    run.other_failures = [(f.vehicle, f.t_s) for f in controller.health.failures if f.vehicle != vehicle]
    run.solver_built_once = controller.mpc.backend is backend and controller.mpc.build_seconds == built_s
    lo, hi = run.tilt_cos_range
    run.margins = {"tilt_band": min(lo - lim.tilt_cos_min, lim.tilt_cos_max - hi),
                   "angular_rate_rad_s": lim.omega_max_rad_s - run.max_rate_rad_s,
                   "thrust_N": float(airframe.vehicle.max_thrust_N) - run.max_thrust_cmd_N,
                   "joint_range": run.min_joint_margin,
                   "obstacle_m": run.min_clearance_m}
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "run.json").write_text(json.dumps(run.to_json(), indent=2) + "\n")
    return run


@dataclass
class _Operator:
    """The operator's part: hold where the load is when the controller reports a failure, then land.

    The hold keeps the flight attitude: the measured one may lie outside the nominal band after
    the failure's jolt, and the NMPC refuses such a reference (DecisionLogic's HOLD keeps it).
    """

    logic: DecisionLogic
    flight_rotation: np.ndarray
    rest_since_s: float = math.nan

    def tick(self, run: VehicleRun, state, t: float) -> str:
        """Act on this tick's state; returns why the run must stop ("" to go on)."""
        if math.isfinite(run.detected_t_s) and not math.isfinite(run.hold_requested_t_s):
            held = self.logic.set_goal(state.position_m, self.flight_rotation)
            if not held.accepted:
                return f"hold refused at t = {t:.2f} s: {held.reason}"
            run.hold_requested_t_s = t
        if not math.isfinite(run.hold_requested_t_s) or math.isfinite(run.landing_requested_t_s):
            return ""
        at_rest = (float(np.linalg.norm(state.velocity_m_s)) <= HOLD_SPEED_M_S
                   and float(np.linalg.norm(state.position_m - self.logic.goal_position_m))
                   <= self.logic.limits.position_tolerance_m)
        if not at_rest:
            self.rest_since_s = math.nan
            return ""
        if not math.isfinite(self.rest_since_s):
            self.rest_since_s = t
        if t - self.rest_since_s >= HOLD_SETTLE_S:
            run.hold_reached_t_s = self.rest_since_s
            landing = self.logic.request_mode(FlightMode.LANDING)
            if not landing.accepted:
                return f"landing refused at t = {t:.2f} s: {landing.reason}"
            run.landing_requested_t_s = t
        return ""


def _account(run: VehicleRun, d, out) -> None:
    """Extremes over the ticks from the injection on."""
    run.ticks_after_fault += 1
    run.min_clearance_m = min(run.min_clearance_m, d.obstacle_clearance_m)
    run.tilt_cos_range = (min(run.tilt_cos_range[0], d.tilt_cos), max(run.tilt_cos_range[1], d.tilt_cos))
    run.max_rate_rad_s = max(run.max_rate_rad_s, d.rate_rad_s)
    run.max_thrust_cmd_N = max(run.max_thrust_cmd_N, max(c.thrust_N for c in out.commands))
    run.allocation_infeasible_ticks += int(not d.allocation_feasible)
    run.outside_tube_ticks += int(not d.inside_tube)

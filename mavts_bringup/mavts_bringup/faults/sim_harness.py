"""Injectors for the offline solver and disturbance rows, and what they read back.

Everything here wraps a part of the system from outside: :class:`FaultySolver` stands in for the
NMPC's back end (``NominalMpc.backend``, the object the NMPC is given) and corrupts chosen solves;
:class:`Gust` stands in for the simulator's seeded disturbance source for a time window;
:class:`RecordingController` passes every call through to the controller under test and keeps its
outputs (the diagnostics the controller publishes), which is all a row judges from.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mavts_controller.mpc.solver import BackendResult
from mavts_plant.disturbance import DisturbanceSample

SOLVER_FAULTS = ("failure", "nan", "overrun")
OFFLINE_CONFIG = "paper_6quad"
OFFLINE_SCENARIO = "short"


class FaultySolver:
    """The NMPC's back end, wrapped: while ``fault`` is set each solve is corrupted.

    ``failure``: the solve reports failure (status ``injected_failure``), as a failed QP does.
    ``nan``: the solve claims success with NaN in its decision vector (the worst case: a solver that
    does not notice). ``overrun``: the real solve, then the calling thread spins until it has used
    ``overrun_cpu_s`` more CPU time (``time.thread_time``), so both clocks the NMPC can judge its
    budget on (``budget_clock`` ``cpu`` and ``wall``) see the overrun.
    """

    def __init__(self, backend: Any, overrun_cpu_s: float) -> None:
        self.backend = backend
        self.overrun_cpu_s = float(overrun_cpu_s)
        self.fault: str | None = None
        self.injected = 0

    def __getattr__(self, name: str) -> Any:  # compiled, was_cached, ...: the real back end's
        return getattr(self.backend, name)

    def solve(self, w0: np.ndarray, p: np.ndarray, lbw: np.ndarray, ubw: np.ndarray,
              max_iterations: int, budget_s: float = math.inf) -> BackendResult:
        result = self.backend.solve(w0, p, lbw, ubw, max_iterations, budget_s)
        if self.fault is None:
            return result
        self.injected += 1
        if self.fault == "failure":
            return BackendResult(result.w, False, "injected_failure", result.iterations, result.cost)
        if self.fault == "nan":
            w = np.array(result.w, dtype=float)
            w[::5] = math.nan
            return BackendResult(w, True, result.status, result.iterations, result.cost)
        end = time.thread_time() + self.overrun_cpu_s
        while time.thread_time() < end:  # burn CPU: the clock budget_clock="cpu" reads
            pass
        return result


@dataclass
class Gust:
    """The run's disturbance source, with a steady push beyond its bound in ``[t0_s, t0_s + duration_s)``.

    Inside the window every component of the load's translational and rotational disturbance is held
    at ``factor`` times its bound (a steady gust, the worst case of that bound, where the seeded draws
    average out); the vehicles' channels keep their draws, scaled by ``factor``. Outside it the
    seeded draws pass through unchanged.
    """

    source: Any
    t0_s: float
    duration_s: float
    factor: float

    def at(self, t_s: float) -> DisturbanceSample:
        sample = self.source.at(t_s)
        if not (self.t0_s - 1e-9 <= t_s < self.t0_s + self.duration_s - 1e-9):
            return sample
        b = self.source.bounds
        return DisturbanceSample(load_accel_m_s2=np.full(3, self.factor * b.load_m_s2),
                                 load_ang_accel_rad_s2=np.full(3, self.factor * b.load_rad_s2),
                                 vehicle_ang_accel_rad_s2=self.factor * sample.vehicle_ang_accel_rad_s2,
                                 vehicle_accel_m_s2=self.factor * sample.vehicle_accel_m_s2)


@dataclass
class Tick:
    """One controller call as its output showed it."""

    t_s: float
    diagnostics: Any
    thrust_N: np.ndarray
    rotation_cmd: np.ndarray


@dataclass
class RecordingController:
    """The controller under test, unchanged, with its outputs kept; ``before_step(t_s)`` arms injectors."""

    controller: Any
    before_step: Any = None
    ticks: list[Tick] = field(default_factory=list)

    def step(self, load_state: Any, vehicle_states: Any, reference: Any, t_s: float) -> Any:
        if self.before_step is not None:
            self.before_step(t_s)
        out = self.controller.step(load_state, vehicle_states, reference, t_s)
        self.ticks.append(Tick(float(t_s), out.diagnostics, np.array([c.thrust_N for c in out.commands]),
                               np.array([c.rotation_cmd for c in out.commands])))
        return out


def offline_run(seed: int, before_step: Any = None, wrap_controller: Any = None,
                wrap_disturbance: Any = None) -> tuple[Any, RecordingController, Any]:
    """One closed loop of :data:`OFFLINE_SCENARIO` on :data:`OFFLINE_CONFIG` with the injectors given.

    ``wrap_controller(controller)`` is called once before the run (e.g. to wrap its back end).
    Returns (SimulationResult, the recorder, the airframe).
    """
    from mavts_plant.study.controllers import build_controller
    from mavts_plant.study.sim_cli import load_inputs
    from mavts_plant.study.simulator import SimulationSettings, simulate

    airframe, scenario = load_inputs(OFFLINE_CONFIG, OFFLINE_SCENARIO)
    settings = SimulationSettings(seed=seed)
    controller = build_controller("tube_mpc", airframe, scenario.realise(seed))
    if wrap_controller is not None:
        wrap_controller(controller)
    recorder = RecordingController(controller, before_step)
    result = simulate(airframe, scenario, settings, controller=recorder, wrap_disturbance=wrap_disturbance)
    return result, recorder, airframe


def setpoints_in_bounds(ticks: list[Tick], max_thrust_N: float) -> tuple[bool, str]:
    """Every command that reached the plant is finite, 0 <= T_i <= T_max, and a rotation."""
    for tick in ticks:
        R = tick.rotation_cmd
        if not (np.isfinite(tick.thrust_N).all() and np.isfinite(R).all()):
            return False, f"non-finite setpoint at t = {tick.t_s:.2f} s"
        if tick.thrust_N.min() < 0.0 or tick.thrust_N.max() > max_thrust_N + 1e-9:
            return False, f"thrust {tick.thrust_N.max():.2f} N outside [0, {max_thrust_N:.2f}] at t = {tick.t_s:.2f} s"
        orth = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max()
        if orth > 1e-6:
            return False, f"setpoint attitude not a rotation (|R^T R - I| = {orth:.1e}) at t = {tick.t_s:.2f} s"
    return True, ""


def window_margins(ticks: list[Tick]) -> dict[str, float]:
    """Smallest margins (positive = inside) over ``ticks``."""
    d = [t.diagnostics for t in ticks]
    return {"obstacle_clearance_m": min(x.obstacle_clearance_m for x in d),
            "load_tilt": min(x.tilt_margin for x in d),
            "angular_rate_rad_s": min(x.rate_margin_rad_s for x in d),
            "nominal_input_N": min(min(x.nominal_margin_h_N, x.nominal_margin_z_N) for x in d),
            "nominal_torque_Nm": min(x.nominal_margin_tau_Nm for x in d)}

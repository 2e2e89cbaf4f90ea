"""The offline simulator in Foxglove: live (``sim --viz``), into an MCAP file (``sim --mcap``), and
any finished run into an MCAP file (:func:`write_trial_mcap`, used for campaign trials).

:class:`ViewedController` wraps the run's controller: it passes every ``step`` through
unchanged, then hands the tick (the load state and vehicle states the controller was given,
its commands, nominal plan and tube) to a :class:`Streamer`, and, when a speed is set, sleeps
so that simulated time runs at ``speed`` times the wall clock. Viewing reads the control
loop's values and never changes them. Message times (log time and stamps) are simulated time
from 0 [ns]; the scene at most ``SCENE_RATE_HZ`` and the plots at most ``PLOT_RATE_HZ`` by
simulated time, so at the 100 Hz control rate the scene carries every 4th tick.
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from mavts_plant.study import viz_plots
from mavts_plant.study.scene import SceneBuilder, SceneGeometry, Snapshot, geometry_from_airframe
from mavts_plant.study.viz_sink import PLOT_RATE_HZ, SCENE_RATE_HZ, FoxgloveSink, RateGate


class Streamer:
    """Snapshots through the rate gates into a :class:`FoxgloveSink`; nothing is built while no sink listens."""

    def __init__(self, geometry: SceneGeometry, sink: FoxgloveSink, scene_rate_hz: float = SCENE_RATE_HZ,
                 plot_rate_hz: float = PLOT_RATE_HZ) -> None:
        self.geometry, self.sink = geometry, sink
        self.builder = SceneBuilder(geometry)
        self.scene_gate, self.plot_gate = RateGate(scene_rate_hz), RateGate(plot_rate_hz)
        self.scenes_sent = 0

    def emit(self, snapshot: Snapshot, solver: dict[str, Any] | None = None) -> None:
        t_ns = int(round(snapshot.t_s * 1e9))
        scene_due, plot_due = self.scene_gate.ready(snapshot.t_s), self.plot_gate.ready(snapshot.t_s)
        if not self.sink.listening():
            return
        if scene_due:
            self.sink.log_scene(self.builder.build(snapshot), t_ns, t_ns)
            self.scenes_sent += 1
        if plot_due:
            for name, values in viz_plots.state_plots(self.geometry, snapshot).items():
                self.sink.log_plot(name, values, t_ns)
            if solver is not None:
                self.sink.log_plot("solver", solver, t_ns)


class ViewedController:
    """A controller whose every tick is streamed; ``speed`` > 0 paces simulated time to ``speed`` x wall time."""

    def __init__(self, controller: Any, streamer: Streamer, realised: Any, speed: float | None = None) -> None:
        if speed is not None and not speed > 0.0:
            raise ValueError(f"--viz-speed {speed} must be > 0")
        self._controller, self._streamer, self._speed = controller, streamer, speed
        self._goal = (np.asarray(realised.goal_position_m, dtype=float), np.asarray(realised.goal_rotation, dtype=float))
        self._wall0: float | None = None
        self._solves = self._failures = 0

    @property
    def streamer(self) -> Streamer:
        return self._streamer

    def __getattr__(self, name: str) -> Any:
        return getattr(self._controller, name)

    def step(self, load_state: Any, vehicle_states: Any, reference: Any, t_s: float) -> Any:
        output = self._controller.step(load_state, vehicle_states, reference, t_s)
        self._streamer.emit(self._snapshot(load_state, vehicle_states, output, t_s), self._solver(output, t_s))
        self._pace(t_s)
        return output

    def _snapshot(self, load_state: Any, vehicle_states: Any, output: Any, t_s: float) -> Snapshot:
        plan = getattr(self._controller, "plan", None)
        tube = getattr(output, "tube", None)
        return Snapshot(t_s=t_s, position_m=np.asarray(load_state.position_m), rotation=np.asarray(load_state.rotation),
                        vehicle_rotation=np.array([v.rotation for v in vehicle_states]),
                        thrust_N=np.array([v.thrust_N for v in vehicle_states]),
                        vehicle_rotation_cmd=np.array([c.rotation_cmd for c in output.commands]),
                        thrust_cmd_N=np.array([c.thrust_N for c in output.commands]),
                        nominal_positions_m=None if plan is None else np.asarray(plan.states)[:, 0:3],
                        tube_position_m=math.nan if tube is None else float(tube.position_m),
                        goal_position_m=self._goal[0], goal_rotation=self._goal[1])

    def _solver(self, output: Any, t_s: float) -> dict[str, Any] | None:
        diag = getattr(output, "diagnostics", None)
        mpc_t = float(getattr(diag, "mpc_t_s", math.nan))
        if not math.isfinite(mpc_t):
            return None  # no MPC (the baseline)
        if abs(mpc_t - t_s) < 1e-9:  # the plan in use was solved in this tick
            self._solves += 1
            self._failures += 0 if diag.mpc_success else 1
        return viz_plots.solver(t_s, float(diag.mpc_solve_time_s), bool(diag.mpc_success), str(diag.fallback),
                                self._solves, self._failures)

    def _pace(self, t_s: float) -> None:
        if self._speed is None:
            return
        now = time.monotonic()
        if self._wall0 is None:
            self._wall0 = now - t_s / self._speed
        ahead = self._wall0 + t_s / self._speed - now
        if ahead > 0.0:
            time.sleep(ahead)


def run_geometry(airframe: Any, realised: Any) -> SceneGeometry:
    """The scene geometry of a run: the airframe and its realised scenario's obstacles and bands."""
    return geometry_from_airframe(airframe, realised.obstacle_centres_m, realised.obstacle_radii_m,
                                  realised.scenario.constraints.load_tilt_cos,
                                  realised.scenario.constraints.joint_cos_min)


def write_trial_mcap(result: Any, path: str | Path, airframe: Any | None = None, horizon_s: float = 0.7) -> int:
    """Write a finished run (a ``SimulationResult``) as the scene and plot channels into the MCAP ``path``.

    The nominal trajectory drawn at t is the nominal p_bar the run followed over [t, t + horizon_s]
    (the plans themselves are not kept in a result). Returns the number of scene messages.
    """
    series, realised = result.series, result.realised
    if airframe is None:
        from mavts_controller.airframe import load_airframe
        airframe = load_airframe(result.airframe_name)
    sink = FoxgloveSink()
    sink.record(str(path))
    streamer = Streamer(run_geometry(airframe, realised), sink)
    period = float(result.settings.control_period_s)
    ahead = max(int(round(horizon_s / period)), 1)
    records = sorted(result.mpc, key=lambda r: r.t_s)
    r, solves, failures = -1, 0, 0
    try:
        for k, t in enumerate(series.t_s):
            while r + 1 < len(records) and records[r + 1].t_s <= t + 1e-9:
                r += 1
                solves += 1
                failures += 0 if records[r].success else 1
            solver = None if r < 0 else viz_plots.solver(float(t), records[r].solve_time_s, records[r].success,
                                                         records[r].fallback, solves, failures)
            snapshot = Snapshot(t_s=float(t), position_m=series.position_m[k], rotation=series.rotation[k],
                                vehicle_rotation=series.vehicle_rotation[k], thrust_N=series.thrust_actual_N[k],
                                vehicle_rotation_cmd=series.vehicle_rotation_cmd[k], thrust_cmd_N=series.thrust_cmd_N[k],
                                nominal_positions_m=series.nominal_position_m[k:k + ahead + 1:10],
                                tube_position_m=float(series.tube_position_m[k]),
                                goal_position_m=realised.goal_position_m, goal_rotation=realised.goal_rotation)
            streamer.emit(snapshot, solver)
    finally:
        sink.close()
    return streamer.scenes_sent


def keep_failed_trial(result: Any, metrics: dict[str, Any], directory: str | Path, airframe: Any | None = None) -> str | None:
    """``campaign --mcap-failures``: the MCAP of a trial that failed a constraint, else nothing.

    Writes ``directory/trial_tau<T_a>_seed<seed>.mcap`` when ``metrics["constraints_fulfilled"]`` is
    false and returns its path (to be stored in the trial's metrics); None for a trial that held.
    """
    if metrics.get("constraints_fulfilled", False):
        return None
    tau = float(result.actuator.time_constant_s)
    path = Path(directory) / f"trial_tau{tau:.3f}_seed{int(result.settings.seed)}.mcap"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_trial_mcap(result, path, airframe)
    return str(path)

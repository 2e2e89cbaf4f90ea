"""Offline closed-loop simulator: a controller of the core against the full plant, in one process, no ROS.

Timing (Algorithm 1): the controller's ``step()`` is called every control period
(default 10 ms, 100 Hz) and solves its MPC internally at its own sample time
(0.1 s); the commands are held for the period while the plant integrates in 1 ms
steps with each vehicle's FC at 500 Hz (:mod:`mavts_plant.plant`). Disturbances are
drawn from ``default_rng`` streams derived from the seed (:mod:`mavts_plant.disturbance`).
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from mavts_plant.actuator import ActuatorParams
from mavts_plant.disturbance import DisturbanceGenerator
from mavts_plant.flight_controller import DEFAULT_B_HAT_MAX_RAD_S2, FlightControllerParams
from mavts_plant.plant import (Plant, PlantConfig, commands_to_vector, plant_model_from_airframe,
                               rotor_params_from_airframe)
from mavts_plant.rotor import DEFAULT_FLAPPING_RAD_PER_M_S
from mavts_plant.scenario import RealisedScenario, Scenario

CONTROLLERS = ("tube_mpc", "baseline")
# A run is stopped as diverged when the COM leaves this distance from start and goal [m]
# or the load spins faster than this [rad/s]: beyond both nothing can be recovered.
DIVERGENCE_DISTANCE_M = 50.0
DIVERGENCE_RATE_RAD_S = 20.0
# ... or when the load tilts beyond 60 deg from level (e3^T R0 e3 < 0.5): far outside any
# band a scenario can state, the vehicles' joint cones cannot hold it any more.
DIVERGENCE_TILT_COS = 0.5
_DISTURBANCE_STREAM = 0xD157


@dataclass(frozen=True)
class SimulationSettings:
    """What a run needs besides the scenario.

    Attributes
    ----------
    controller : ``tube_mpc`` or ``baseline``.
    seed : seeds the start randomisation and the disturbances.
    actuator_time_constant_s : T_a [s]; None takes the airframe's value.
    actuator_delay_s : tau_a [s]; None takes the airframe's value.
    plant_step_s, control_period_s, fc_rate_hz : timing [s, s, Hz].
    flapping_rad_per_m_s : first-order flapping coefficient [rad/(m/s)].
    compile_plant : compile the plant step with gcc (cached).
    fc_law : ``compiled`` or ``core`` (see :mod:`mavts_plant.flight_controller`).
    start_at_first_command : vehicles start at the controller's t = 0 attitude and thrust
        commands (else level, m_t g / n each: the static balance).
    b_hat_max_rad_s2 : projection bound of the FCs' adaptive estimate (None: unbounded).
    """

    controller: str = "tube_mpc"
    seed: int = 0
    actuator_time_constant_s: float | None = None
    actuator_delay_s: float | None = None
    plant_step_s: float = 0.001
    control_period_s: float = 0.01
    fc_rate_hz: float = 500.0
    flapping_rad_per_m_s: float = DEFAULT_FLAPPING_RAD_PER_M_S
    compile_plant: bool = True
    fc_law: str = "compiled"
    start_at_first_command: bool = True
    b_hat_max_rad_s2: float | None = DEFAULT_B_HAT_MAX_RAD_S2

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller = {self.controller!r} must be one of {CONTROLLERS}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"seed = {self.seed!r} must be an integer >= 0")
        if self.actuator_time_constant_s is not None and not (0.0 < self.actuator_time_constant_s <= 1.0):
            raise ValueError(f"actuator_time_constant_s = {self.actuator_time_constant_s} must be in (0, 1] s")


@dataclass
class TimeSeries:
    """Samples at the control rate (one per controller tick), all SI, frames as named."""

    t_s: np.ndarray
    position_m: np.ndarray  # (T, 3) p0 [{E}]
    rotation: np.ndarray  # (T, 3, 3) R0
    velocity_m_s: np.ndarray  # (T, 3) v0 [{E}]
    angular_velocity_rad_s: np.ndarray  # (T, 3) omega0 [{F_l}]
    nominal_position_m: np.ndarray  # (T, 3) p_bar (NaN when the controller has no nominal)
    nominal_rotation: np.ndarray  # (T, 3, 3) R_bar
    tube_position_m: np.ndarray  # (T,) position tube radius (NaN without tube)
    tube_attitude: np.ndarray  # (T,) attitude tube L_R
    velocity_tube_ratio: np.ndarray  # (T,) ||v0 - v_bar|| / velocity tube (NaN without tube)
    rate_tube_ratio: np.ndarray  # (T,) ||omega0 - R0^T R_bar omega_bar|| / rate tube (NaN without tube)
    wrench_margin: np.ndarray  # (T, 3) margins of u_0,d in U_w before allocation: horizontal, vertical [N], torque
    vehicle_rotation: np.ndarray  # (T, n, 3, 3) R_i
    vehicle_rotation_cmd: np.ndarray  # (T, n, 3, 3) R_bar_i
    thrust_cmd_N: np.ndarray  # (T, n)
    thrust_actual_N: np.ndarray  # (T, n)
    rotor_speed_rad_s: np.ndarray  # (T, n, 4)

    @staticmethod
    def allocate(n_samples: int, n: int) -> "TimeSeries":
        nan = np.nan
        return TimeSeries(
            t_s=np.full(n_samples, nan), position_m=np.full((n_samples, 3), nan),
            rotation=np.full((n_samples, 3, 3), nan), velocity_m_s=np.full((n_samples, 3), nan),
            angular_velocity_rad_s=np.full((n_samples, 3), nan), nominal_position_m=np.full((n_samples, 3), nan),
            nominal_rotation=np.full((n_samples, 3, 3), nan), tube_position_m=np.full(n_samples, nan),
            tube_attitude=np.full(n_samples, nan), velocity_tube_ratio=np.full(n_samples, nan),
            rate_tube_ratio=np.full(n_samples, nan), wrench_margin=np.full((n_samples, 3), nan),
            vehicle_rotation=np.full((n_samples, n, 3, 3), nan),
            vehicle_rotation_cmd=np.full((n_samples, n, 3, 3), nan), thrust_cmd_N=np.full((n_samples, n), nan),
            thrust_actual_N=np.full((n_samples, n), nan), rotor_speed_rad_s=np.full((n_samples, n, 4), nan))

    def truncate(self, k: int) -> "TimeSeries":
        return TimeSeries(**{name: value[:k] for name, value in self.__dict__.items()})

    def as_arrays(self) -> dict[str, np.ndarray]:
        return dict(self.__dict__)


@dataclass
class MpcRecord:
    """One MPC solve seen through the controller's diagnostics."""

    t_s: float
    solve_time_s: float
    success: bool
    fallback: str


@dataclass
class SimulationResult:
    """Everything a run produced (metrics are computed from it by :mod:`mavts_plant.study.metrics`)."""

    realised: RealisedScenario
    settings: SimulationSettings
    airframe_name: str
    series: TimeSeries
    mpc: list[MpcRecord]
    diverged: bool
    divergence_reason: str
    wall_time_s: float
    simulated_s: float
    actuator: ActuatorParams
    max_thrust_N: float
    tube: Any = None  # TubeRadii of the controller, if any
    extra: dict[str, Any] = field(default_factory=dict)
    joint_offsets_m: np.ndarray | None = None  # (n, 3) l_i in {F_c} [m] (Lemma 3's torque error)
    attitude_tracking_delta_R: float | None = None  # the Delta_R the controller's tube assumes [-]


def level_vehicle_rotation(R0: np.ndarray) -> np.ndarray:
    """Vehicle attitude with R_i e3 = e3 and the load's heading: R_align R0 with R_align R0 e3 = e3.

    With all thrusts along -e3 and equal to m_t g / n, the load hangs in static balance
    (for joints symmetric about the system COM), which is the start of every run.
    """
    from mavts_controller.so3 import exp_so3
    z = R0[:, 2]
    axis = np.cross(z, np.array([0.0, 0.0, 1.0]))
    s, c = np.linalg.norm(axis), float(z[2])
    if s < 1e-12:
        return R0.copy()
    return exp_so3(axis / s * np.arctan2(s, c)) @ R0


def _nominal_of(output: Any) -> tuple[np.ndarray | None, np.ndarray | None]:
    nominal = getattr(output, "nominal", None)
    if nominal is None:
        return None, None
    return getattr(nominal, "position_m", None), getattr(nominal, "rotation", None)


def _mpc_record_of(output: Any, t_s: float) -> MpcRecord | None:
    """The MPC solve made in this tick, if any.

    ``ControlDiagnostics.mpc_t_s`` is the sample time of the plan in use, so a plan
    stamped with the current time was solved in this call.
    """
    diag = getattr(output, "diagnostics", None)
    mpc_t = getattr(diag, "mpc_t_s", None)
    # NaN (the baseline: no MPC) or an older plan: no solve in this call.
    if mpc_t is None or not np.isfinite(float(mpc_t)) or abs(float(mpc_t) - t_s) > 1e-9:
        return None
    return MpcRecord(t_s=t_s, solve_time_s=float(getattr(diag, "mpc_solve_time_s", np.nan)),
                     success=bool(getattr(diag, "mpc_success", False)),
                     fallback=str(getattr(diag, "fallback", "none")))


def build_plant(airframe: Any, scenario: Scenario, settings: SimulationSettings,
                plant_cache: dict | None = None) -> Plant:
    """The plant for a run; ``plant_cache`` reuses one built Function for every T_a of a campaign."""
    T_a = settings.actuator_time_constant_s or airframe.vehicle.actuator_time_constant_s
    tau_a = airframe.vehicle.actuator_delay_s if settings.actuator_delay_s is None else settings.actuator_delay_s
    actuator = ActuatorParams(time_constant_s=float(T_a), delay_s=float(tau_a))
    config = PlantConfig(step_s=settings.plant_step_s, control_period_s=settings.control_period_s,
                         actuator=actuator,
                         rotor=rotor_params_from_airframe(airframe, flapping_rad_per_m_s=settings.flapping_rad_per_m_s),
                         fc=FlightControllerParams(rate_hz=settings.fc_rate_hz, law=settings.fc_law,
                                                   b_hat_max_rad_s2=settings.b_hat_max_rad_s2),
                         disturbance=scenario.disturbance, compile=settings.compile_plant)
    # T_a is a run-time input of the compiled Function, so it is not part of the key.
    key = (airframe.name, PlantConfig(**{**config.__dict__, "actuator": ActuatorParams(delay_s=float(tau_a))}))
    if plant_cache is not None and key in plant_cache:
        plant = plant_cache[key]
        plant.set_actuator(actuator)
        return plant
    plant = Plant(plant_model_from_airframe(airframe), config)
    if plant_cache is not None:
        plant_cache[key] = plant
    return plant


def reset_at_start(plant: Plant, realised: RealisedScenario) -> None:
    """Start state of a run: the realised pose at rest, vehicles level, each giving m_t g / n."""
    rb, n = plant.model.rigid_body, plant.model.n
    R_level = level_vehicle_rotation(realised.initial_rotation)
    plant.reset(realised.initial_position_m, realised.initial_rotation, np.zeros(3), np.zeros(3),
                [R_level] * n, np.full(n, rb.m_t_kg * rb.gravity_m_s2 / n))


def start_disturbances(scenario: Scenario, n: int, seed: int) -> DisturbanceGenerator:
    """The run's disturbance generator: a stream of ``seed`` of its own, so a seed gives the same draws everywhere."""
    sequence = np.random.SeedSequence([int(seed), _DISTURBANCE_STREAM])
    return DisturbanceGenerator(scenario.disturbance, n, int(sequence.generate_state(1)[0]))


def start_at_first_command(plant: Plant, controller: Any, realised: RealisedScenario, reference: Any,
                           max_thrust_N: float) -> None:
    """Decision D7: the vehicles start where the controller wants them at t = 0.

    As if it had been flying them, so a run does not begin with an inner-loop transient that
    depends on conventions (e.g. the yaw of (46)) rather than on the controller. A controller
    that refuses the start is left to fail in the first tick of the run's loop.
    """
    try:
        first = controller.step(plant.load_state(), plant.vehicle_states(), reference, 0.0)
    except (ValueError, FloatingPointError, np.linalg.LinAlgError):
        return
    thrusts = np.clip([c.thrust_N for c in first.commands], 0.0, max_thrust_N)
    plant.reset(realised.initial_position_m, realised.initial_rotation, np.zeros(3), np.zeros(3),
                [np.asarray(c.rotation_cmd) for c in first.commands], thrusts)


def simulate(airframe: Any, scenario: Scenario, settings: SimulationSettings, controller: Any | None = None,
             progress: Callable[[float, float], None] | None = None,
             plant_cache: dict | None = None,
             wrap_disturbance: Callable[[DisturbanceGenerator], Any] | None = None) -> SimulationResult:
    """Run one closed loop.

    ``controller`` defaults to :func:`mavts_plant.study.controllers.build_controller` for
    ``settings.controller``; ``plant_cache`` (a dict owned by the caller) lets repeated
    runs with the same airframe and plant settings reuse the built plant Function;
    ``wrap_disturbance`` is given the run's seeded generator and returns what the loop
    draws from instead (anything with ``at(t_s) -> DisturbanceSample``: a fault harness's gust).
    """
    realised = scenario.realise(settings.seed)
    plant = build_plant(airframe, scenario, settings, plant_cache)
    model, actuator = plant.model, plant.config.actuator
    if controller is None:
        from mavts_plant.study.controllers import build_controller
        controller = build_controller(settings.controller, airframe, realised)
    from mavts_controller.state import LoadReference

    n = model.n
    reset_at_start(plant, realised)
    reference = LoadReference(position_m=realised.goal_position_m, rotation=realised.goal_rotation, mode="flight")
    if settings.start_at_first_command:
        start_at_first_command(plant, controller, realised, reference, float(airframe.vehicle.max_thrust_N))
    disturbance = start_disturbances(scenario, n, settings.seed)
    disturbance_seed = disturbance.seed  # the generator's own seed, derived from the run's
    if wrap_disturbance is not None:
        disturbance = wrap_disturbance(disturbance)

    n_ticks = int(round(scenario.duration_s / settings.control_period_s))
    series = TimeSeries.allocate(n_ticks + 1, n)
    mpc: list[MpcRecord] = []
    diverged, reason, tube = False, "", None
    start_goal = np.vstack([realised.initial_position_m, realised.goal_position_m])
    wall0 = time.perf_counter()
    k = 0
    for k in range(n_ticks + 1):
        t = k * settings.control_period_s
        if not plant.state_is_finite():
            diverged, reason = True, f"non-finite plant state at t = {t:.2f} s"
            break
        if _left_bounded_region(plant, start_goal):
            diverged, reason = True, f"state left the bounded region at t = {t:.2f} s"
            break
        load_state = plant.load_state()
        try:
            output = controller.step(load_state, plant.vehicle_states(), reference, t)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
            diverged, reason = True, f"controller failed at t = {t:.2f} s: {exc}"
            break
        _record(series, k, t, plant, load_state, output)
        if tube is None:
            tube = getattr(output, "tube", None)
        rec = _mpc_record_of(output, t)
        if rec is not None:
            mpc.append(rec)
        if k == n_ticks:
            break
        plant.advance(commands_to_vector(output.commands), disturbance.at(t))
        if progress is not None and k % 50 == 0:
            progress(t, scenario.duration_s)
    wall = time.perf_counter() - wall0
    n_done = k + 1 if not diverged else k
    return SimulationResult(realised=realised, settings=settings, airframe_name=airframe.name,
                            series=series.truncate(n_done), mpc=mpc, diverged=diverged, divergence_reason=reason,
                            wall_time_s=wall, simulated_s=max(n_done - 1, 0) * settings.control_period_s,
                            actuator=actuator, max_thrust_N=float(airframe.vehicle.max_thrust_N), tube=tube,
                            extra={"plant_compiled": plant.compiled, "fc_rate_hz": settings.fc_rate_hz,
                                   "plant_step_s": settings.plant_step_s,
                                   "control_period_s": settings.control_period_s,
                                   "flapping_rad_per_m_s": settings.flapping_rad_per_m_s,
                                   "final_adaptive_estimates_rad_s2": plant.adaptive_estimates().tolist(),
                                   "disturbance_seed": disturbance_seed},
                            joint_offsets_m=np.array(model.rigid_body.l_m),
                            attitude_tracking_delta_R=float(airframe.disturbance_bounds.attitude_tracking_delta_R))


def _left_bounded_region(plant: Plant, start_goal_m: np.ndarray) -> bool:
    """The divergence test of the loop: COM far from both start and goal, load spinning or tilted past 60 deg."""
    w0 = plant.angular_velocity_rad_s()
    rate = math.sqrt(float(w0.dot(w0)))  # = np.linalg.norm(w0), without its dispatch
    return bool(np.linalg.norm(start_goal_m - plant.position_m(), axis=1).min() > DIVERGENCE_DISTANCE_M
                or rate > DIVERGENCE_RATE_RAD_S or plant.rotation()[2, 2] < DIVERGENCE_TILT_COS)


def _record(series: TimeSeries, k: int, t: float, plant: Plant, load_state: Any, output: Any) -> None:
    # the load's sample is the state the controller was given (the plant has not moved since)
    series.t_s[k] = t
    series.position_m[k] = load_state.position_m
    series.rotation[k] = load_state.rotation
    series.velocity_m_s[k] = load_state.velocity_m_s
    series.angular_velocity_rad_s[k] = load_state.angular_velocity_rad_s
    p_nom, R_nom = _nominal_of(output)
    if p_nom is not None:
        series.nominal_position_m[k] = p_nom
    if R_nom is not None:
        series.nominal_rotation[k] = R_nom
    tube = getattr(output, "tube", None)
    if tube is not None:
        series.tube_position_m[k] = float(getattr(tube, "position_m", np.nan))
        series.tube_attitude[k] = float(getattr(tube, "attitude_error", np.nan))
    diag = getattr(output, "diagnostics", None)
    if tube is not None and hasattr(diag, "wrench_margin_tau_Nm"):  # the tube-MPC's ControlDiagnostics
        series.velocity_tube_ratio[k] = diag.velocity_tube_ratio
        series.rate_tube_ratio[k] = diag.rate_tube_ratio
        series.wrench_margin[k] = (diag.wrench_margin_h_N, diag.wrench_margin_z_N, diag.wrench_margin_tau_Nm)
    series.vehicle_rotation[k] = plant.vehicle_rotations()
    series.vehicle_rotation_cmd[k] = np.array([c.rotation_cmd for c in output.commands])
    series.thrust_cmd_N[k] = [c.thrust_N for c in output.commands]
    series.thrust_actual_N[k] = plant.vehicle_thrusts_N()
    series.rotor_speed_rad_s[k] = plant.rotor_speeds_rad_s()


def stderr_progress(label: str) -> Callable[[float, float], None]:
    """A one-line progress display on stderr (``\\r``-updated); tqdm is not a dependency."""
    def show(t_s: float, total_s: float) -> None:
        frac = min(max(t_s / total_s, 0.0), 1.0) if total_s > 0 else 1.0
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r{label} [{bar:<30}] {t_s:6.2f}/{total_s:.2f} s")
        sys.stderr.flush()
    return show

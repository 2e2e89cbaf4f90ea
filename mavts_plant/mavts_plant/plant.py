"""The MAVTS plant: load + n quadrotors with flight controllers, rotors, actuators, flapping, disturbances.

One :class:`Plant` advances the full dynamics by one control period (default 10 ms)
per call with the vehicle commands held (zero-order hold), in fixed plant steps
(default 1 ms) integrated by :func:`mavts_plant.rigid_body.rkmk4_step`, with each
vehicle's FC (:mod:`mavts_plant.flight_controller`) ticking every FC period
(default 2 ms). The whole control period is one CasADi SX Function (optionally
compiled with gcc and cached), which is what makes campaigns fast.

Everything the load feels comes from the rotors: u0 = B Upsilon (13) with
Upsilon_i = R0^T F_i and F_i = T_i R_i d_i, T_i = k_f sum_j omega_j^2 from the
actual rotor speeds after the actuator dynamics, R_i the actual attitude from (11),
and d_i the flapping-tilted thrust direction (never exactly -e3).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from mavts_controller.solver_cache import BufferedCall

from mavts_plant.actuator import ActuatorParams, discretise
from mavts_plant.disturbance import DisturbanceBounds, DisturbanceSample, disturbance_vector_size
from mavts_plant.flight_controller import (FlightControllerParams, attitude_torque_sx, mix_to_rotor_speed,
                                           mix_to_rotor_speed_sx)
from mavts_plant.rigid_body import (RigidBodyParams, RigidBodySX, mat_from_row_major, pack_rigid_body,
                                    pack_rigid_body_numeric, rigid_body_state_size, rkmk4_step, unpack_rigid_body)
from mavts_plant.rotor import ROTORS_PER_VEHICLE, RotorParams, flapped_thrust_direction_sx, rotor_wrench_sx

DEFAULT_STEP_S = 0.001
DEFAULT_CONTROL_PERIOD_S = 0.01
MAX_STEP_S = 0.001
COMMAND_SIZE = 16  # per vehicle: R_cmd (9, row-major), w_cmd (3), a_cmd (3), thrust (1)
# Ratios of periods must be whole numbers to this tolerance.
_RATIO_TOL = 1e-9


def _whole_ratio(numerator: float, denominator: float, what: str) -> int:
    ratio = numerator / denominator
    k = int(round(ratio))
    if k < 1 or abs(ratio - k) > _RATIO_TOL * max(1.0, ratio):
        raise ValueError(f"{what} = {ratio:.6g} must be a whole number >= 1")
    return k


@dataclass(frozen=True)
class PlantConfig:
    """Settings of the plant (defaults: the paper's set-up, decisions in docs/plant_model.md).

    Attributes
    ----------
    step_s : float
        Fixed integration step h [s], at most 1 ms.
    control_period_s : float
        Period of the outer controller, i.e. of one :meth:`Plant.advance` [s].
    actuator, rotor, fc, disturbance :
        Sub-models' parameters.
    compile : bool
        Generate C for the step Function, compile with gcc and cache the library.
    """

    step_s: float = DEFAULT_STEP_S
    control_period_s: float = DEFAULT_CONTROL_PERIOD_S
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    rotor: RotorParams = field(default_factory=RotorParams)
    fc: FlightControllerParams = field(default_factory=FlightControllerParams)
    disturbance: DisturbanceBounds = field(default_factory=DisturbanceBounds)
    compile: bool = False

    def __post_init__(self) -> None:
        if not (np.isfinite(self.step_s) and 0.0 < self.step_s <= MAX_STEP_S):
            raise ValueError(f"plant step_s = {self.step_s} must be in (0, {MAX_STEP_S}] s")
        self.fc_steps
        self.fc_ticks_per_control
        if self.disturbance.redraw_period_s < self.control_period_s - 1e-12:
            raise ValueError(f"disturbance.redraw_period_s = {self.disturbance.redraw_period_s} must be >= "
                             f"control_period_s = {self.control_period_s} (draws are held per control period)")

    @property
    def fc_steps(self) -> int:
        """Plant steps per FC period."""
        return _whole_ratio(1.0 / self.fc.rate_hz, self.step_s, "FC period / plant step")

    @property
    def fc_ticks_per_control(self) -> int:
        """FC ticks per control period."""
        return _whole_ratio(self.control_period_s, self.fc_steps * self.step_s, "control period / FC period")


@dataclass(frozen=True)
class PlantModel:
    """Physical constants the plant needs, built from an airframe by :func:`plant_model_from_airframe`."""

    rigid_body: RigidBodyParams
    attitude_gains: object  # mavts_controller.airframe.AttitudeGains of (22)-(26)
    w_c_m: np.ndarray  # system COM in {F_l} [m]

    @property
    def n(self) -> int:
        return self.rigid_body.n


def plant_model_from_airframe(airframe) -> PlantModel:
    """Mass properties (8), joint offsets l_i (13) and the FC gains of an ``Airframe``."""
    from mavts_controller.airframe import build_system_model

    model = build_system_model(airframe)
    rb = RigidBodyParams(m_t_kg=float(model.m_t_kg), M_t_kg_m2=np.asarray(model.M_t_kg_m2), l_m=np.asarray(model.l_m),
                         vehicle_mass_kg=float(airframe.vehicle.mass_kg),
                         vehicle_inertia_kg_m2=np.asarray(airframe.vehicle.inertia_kg_m2),
                         gravity_m_s2=float(airframe.gravity_m_s2))
    return PlantModel(rigid_body=rb, attitude_gains=airframe.attitude_gains,
                      w_c_m=np.asarray(model.w_c_m, dtype=float))


def rotor_params_from_airframe(airframe, **overrides) -> RotorParams:
    """Rotor set of the airframe's vehicle (coefficients, arm length, T_m) with optional overrides."""
    v = airframe.vehicle
    values = dict(thrust_coeff_N_s2=float(v.rotor_thrust_coeff_N_s2_rad2),
                  drag_coeff_Nm_s2=float(v.rotor_drag_coeff_Nm_s2_rad2),
                  arm_length_m=float(v.arm_length_m), max_vehicle_thrust_N=float(v.max_thrust_N))
    values.update(overrides)
    return RotorParams(**values)


class StateLayout:
    """Offsets in the flat plant state: rigid body, rotor speeds (4n), delay line (4n each), b_hat (n)."""

    def __init__(self, n: int, history_length: int) -> None:
        self.n = n
        self.rb = slice(0, rigid_body_state_size(n))
        self.rotor = slice(self.rb.stop, self.rb.stop + ROTORS_PER_VEHICLE * n)
        self.history_length = history_length
        self.history = slice(self.rotor.stop, self.rotor.stop + ROTORS_PER_VEHICLE * n * history_length)
        self.b_hat = slice(self.history.stop, self.history.stop + n)
        self.size = self.b_hat.stop


class Plant:
    """Full MAVTS plant (ROS-free). Use :meth:`reset`, then :meth:`advance` once per control period."""

    def __init__(self, model: PlantModel, config: PlantConfig) -> None:
        self.model = model
        self.config = config
        self.n = model.n
        self.h_s = config.step_s
        self.actuator = discretise(config.actuator, config.step_s)
        self._act = np.array([self.actuator.a, self.actuator.b_late, self.actuator.b_early])
        self.layout = StateLayout(self.n, self.actuator.history_length)
        self._x = np.zeros(self.layout.size)
        self._motor = np.ones(ROTORS_PER_VEHICLE * self.n)  # per-rotor speed scale, 1 = healthy
        self.t_s = 0.0
        self.compiled = False
        if config.fc.law == "compiled":
            function = self._build_control_period_function()
        else:
            function = self._build_fc_period_function()
        if config.compile:
            from mavts_controller.solver_cache import compiled_function
            try:
                function, _ = compiled_function(function)
                self.compiled = True
            except RuntimeError:
                # No compiler or a failed build: the SX virtual machine gives the same numbers, slower.
                self.compiled = False
        self._function = function
        self._call = BufferedCall(function)
        self._core_fcs: list | None = None

    # ----------------------------------------------------------------- building
    def _plant_substep(self, st: RigidBodySX, omega_r: ca.SX, history: list[ca.SX], u_k: ca.SX,
                       dist: ca.SX, act: ca.SX, motor: ca.SX) -> tuple[RigidBodySX, ca.SX, list[ca.SX]]:
        """One plant step h: actuator recursion, then RKMK4 of (6), (10), (11) with rotor speeds interpolated.

        ``act`` = (a, b_late, b_early) of :func:`mavts_plant.actuator.discretise`: an input of
        the Function, so one compiled library serves every T_a (the delay split d is structural).
        ``motor`` (4n) scales each rotor's speed command on its way into the motor: 1 for a
        healthy motor (an exact multiplication, so a healthy run is unchanged to the bit), less
        for a failed one (:meth:`fail_vehicle_rotors`).
        """
        n, rotor, rb = self.n, self.config.rotor, self.model.rigid_body
        d = self.actuator.delay_steps
        u_k = u_k * motor
        u_late = u_k if d == 0 else history[d - 1]
        u_early = history[d]
        omega_next = act[0] * omega_r + act[1] * u_late + act[2] * u_early
        new_history = [u_k] + history[:-1]
        d_load_t, d_load_r = dist[0:3], dist[3:6]
        d_veh_r = [dist[6 + 3 * i: 9 + 3 * i] for i in range(n)]
        d_veh_t = [dist[6 + 3 * n + 3 * i: 9 + 3 * n + 3 * i] for i in range(n)]
        Mi = ca.DM(rb.vehicle_inertia_kg_m2)
        l_m = rb.l_m

        def force_fn(s: RigidBodySX, c: float):
            speeds = omega_r + c * (omega_next - omega_r)
            forces, torques = [], []
            for i in range(n):
                thrust, torque = rotor_wrench_sx(speeds[4 * i:4 * i + 4], rotor)
                hub_velocity_E = s.v_m_s + s.R0 @ ca.cross(s.w0_rad_s, ca.DM(l_m[i]))
                direction = flapped_thrust_direction_sx(s.R[i].T @ hub_velocity_E, rotor)
                forces.append(thrust * (s.R[i] @ direction) + rb.vehicle_mass_kg * (s.R[i] @ d_veh_t[i]))
                torques.append(torque + Mi @ d_veh_r[i])
            return forces, torques, d_load_t, d_load_r

        st_next = rkmk4_step(st, rb, force_fn, self.h_s)
        return st_next, omega_next, new_history

    def _unpack(self, x: ca.SX) -> tuple[RigidBodySX, ca.SX, list[ca.SX], ca.SX]:
        L, m = self.layout, ROTORS_PER_VEHICLE * self.n
        st = unpack_rigid_body(x[L.rb], self.n)
        hist = [x[L.history.start + j * m: L.history.start + (j + 1) * m] for j in range(L.history_length)]
        return st, x[L.rotor], hist, x[L.b_hat]

    def _pack(self, st: RigidBodySX, omega_r: ca.SX, hist: list[ca.SX], b_hat: ca.SX) -> ca.SX:
        return ca.vertcat(pack_rigid_body(st), omega_r, *hist, b_hat)

    def _build_control_period_function(self) -> ca.Function:
        """``(x, cmd (16n), dist, act, motor (4n)) -> x_next`` over one control period with the compiled FC law.

        The period calls one FC-tick Function ``fc_ticks_per_control`` times instead of
        unrolling the ticks: the same operations in the same order (so the same numbers),
        but a fifth of the machine code, which then stays in the cache between control
        periods (the unrolled library was 1.3 MB, evicted by the controller every tick).
        """
        n, cfg = self.n, self.config
        tick = self._build_fc_tick_function()
        x = ca.MX.sym("x", self.layout.size)
        cmd = ca.MX.sym("cmd", COMMAND_SIZE * n)
        dist = ca.MX.sym("dist", disturbance_vector_size(n))
        act = ca.MX.sym("act", 3)
        motor = ca.MX.sym("motor", ROTORS_PER_VEHICLE * n)
        x_next = x
        for _tick in range(cfg.fc_ticks_per_control):
            x_next = tick(x_next, cmd, dist, act, motor)
        return ca.Function("mavts_plant_period", [x, cmd, dist, act, motor], [x_next],
                           ["x", "cmd", "dist", "act", "motor"], ["x_next"])

    def _period_symbols(self, input_name: str, input_size: int) -> tuple[ca.SX, ...]:
        """Inputs of an FC-period Function: state, the command input, the disturbance vector, the actuator
        coefficients (a, b_late, b_early) and the per-rotor speed scales (4n, 1 = healthy)."""
        return (ca.SX.sym("x", self.layout.size), ca.SX.sym(input_name, input_size),
                ca.SX.sym("dist", disturbance_vector_size(self.n)), ca.SX.sym("act", 3),
                ca.SX.sym("motor", ROTORS_PER_VEHICLE * self.n))

    def _build_fc_tick_function(self) -> ca.Function:
        """``(x, cmd (16n), dist, act, motor (4n)) -> x_next`` over one FC period: FC law, mixer, plant steps."""
        n, cfg = self.n, self.config
        x, cmd, dist, act, motor = self._period_symbols("cmd", COMMAND_SIZE * n)
        st, omega_r, hist, b_hat = self._unpack(x)
        dt_fc = cfg.fc_steps * self.h_s
        inertia = self.model.rigid_body.vehicle_inertia_kg_m2
        speeds_cmd, b_next = [], []
        for i in range(n):
            c = cmd[COMMAND_SIZE * i: COMMAND_SIZE * (i + 1)]
            torque, b_dot = attitude_torque_sx(st.R[i], st.w_rad_s[i], mat_from_row_major(c[0:9]), c[9:12],
                                               c[12:15], b_hat[i], inertia, self.model.attitude_gains)
            speeds_cmd.append(mix_to_rotor_speed_sx(c[15], torque, cfg.rotor))
            # Euler step kept >= 0, as the core class does (the clip removes discretisation
            # overshoot), and projected onto the bound b_hat_max (D5b).
            b_new = ca.fmax(0.0, b_hat[i] + dt_fc * b_dot)
            if cfg.fc.b_hat_max_rad_s2 is not None:
                b_new = ca.fmin(b_new, cfg.fc.b_hat_max_rad_s2)
            b_next.append(b_new)
        u_k = ca.vertcat(*speeds_cmd)
        for _sub in range(cfg.fc_steps):
            st, omega_r, hist = self._plant_substep(st, omega_r, hist, u_k, dist, act, motor)
        x_next = self._pack(st, omega_r, hist, ca.vertcat(*b_next))
        return ca.Function("mavts_plant_fc_tick", [x, cmd, dist, act, motor], [x_next],
                           ["x", "cmd", "dist", "act", "motor"], ["x_next"])

    def _build_fc_period_function(self) -> ca.Function:
        """``(x, rotor_speed_cmd (4n), dist, act, motor (4n)) -> x_next`` over one FC period (``"core"`` FC law)."""
        x, u, dist, act, motor = self._period_symbols("u", ROTORS_PER_VEHICLE * self.n)
        st, omega_r, hist, b_hat = self._unpack(x)
        for _sub in range(self.config.fc_steps):
            st, omega_r, hist = self._plant_substep(st, omega_r, hist, u, dist, act, motor)
        return ca.Function("mavts_plant_fc_period", [x, u, dist, act, motor],
                           [self._pack(st, omega_r, hist, b_hat)], ["x", "u", "dist", "act", "motor"], ["x_next"])

    # ----------------------------------------------------------------- running
    def set_actuator(self, params: ActuatorParams) -> None:
        """Change T_a (and tau_a within the same whole-step split) without rebuilding the Function."""
        disc = discretise(params, self.h_s)
        if disc.delay_steps != self.actuator.delay_steps:
            raise ValueError(f"actuator delay_s = {params.delay_s} needs {disc.delay_steps} delay steps, this plant "
                             f"was built for {self.actuator.delay_steps}")
        self.actuator = disc
        self._act = np.array([disc.a, disc.b_late, disc.b_early])
        self.config = PlantConfig(**{**self.config.__dict__, "actuator": params})

    def fail_vehicle_rotors(self, vehicle: int, thrust_fraction: float) -> None:
        """Rotor failure of one vehicle from now on (the world's interface, like PX4 SITL's ``failure motor``).

        ``thrust_fraction`` 0 stops its four motors (thrust decays to zero with the actuator
        lag), 0.5 leaves it half its thrust at any command (each rotor speed scaled by
        sqrt(0.5), so its torque authority halves too), 1 heals it. Nothing is told to the
        controller: it sees the vehicle only through its telemetry.
        """
        if not (isinstance(vehicle, (int, np.integer)) and 0 <= vehicle < self.n):
            raise ValueError(f"vehicle = {vehicle!r} must be an index in [0, {self.n})")
        if not (np.isfinite(thrust_fraction) and 0.0 <= thrust_fraction <= 1.0):
            raise ValueError(f"thrust_fraction = {thrust_fraction} must be in [0, 1]")
        start = ROTORS_PER_VEHICLE * int(vehicle)
        self._motor[start:start + ROTORS_PER_VEHICLE] = np.sqrt(float(thrust_fraction))

    @property
    def rotor_output_scales(self) -> np.ndarray:
        """(n, 4) speed scale of every motor (1 = healthy; see :meth:`fail_vehicle_rotors`)."""
        return self._motor.reshape(self.n, ROTORS_PER_VEHICLE).copy()

    def reset(self, position_m, rotation, velocity_m_s, angular_velocity_rad_s,
              vehicle_rotations: list[np.ndarray], vehicle_thrusts_N: np.ndarray,
              vehicle_rates_rad_s: np.ndarray | None = None, t_s: float = 0.0) -> None:
        """Set the state; rotors spin at the speeds that give ``vehicle_thrusts_N`` with zero torque."""
        n = self.n
        if len(vehicle_rotations) != n:
            raise ValueError(f"vehicle_rotations has {len(vehicle_rotations)} entries, expected n = {n}")
        thrusts = np.asarray(vehicle_thrusts_N, dtype=float).reshape(n)
        rates = np.zeros((n, 3)) if vehicle_rates_rad_s is None else np.asarray(vehicle_rates_rad_s, float)
        rb = pack_rigid_body_numeric(position_m, rotation, velocity_m_s, angular_velocity_rad_s,
                                     vehicle_rotations, list(rates))
        speeds = np.concatenate([mix_to_rotor_speed(T, np.zeros(3), self.config.rotor) for T in thrusts])
        L = self.layout
        self._x = np.zeros(L.size)
        self._x[L.rb] = rb
        self._x[L.rotor] = speeds
        self._x[L.history] = np.tile(speeds, L.history_length)
        self.t_s = float(t_s)
        if self.config.fc.law == "core":
            self._core_fcs = [self._core_fc_factory_instance() for _ in range(n)]

    def _core_fc_factory_instance(self):
        from mavts_controller.attitude_control import AdaptiveAttitudeController
        return AdaptiveAttitudeController(self.model.rigid_body.vehicle_inertia_kg_m2, self.model.attitude_gains)

    def advance(self, commands_vector: np.ndarray, disturbance: DisturbanceSample) -> None:
        """Advance one control period with commands held; see :func:`commands_to_vector`."""
        dist = disturbance.as_vector()
        if self.config.fc.law == "compiled":
            self._x = self._call(self._x, commands_vector, dist, self._act, self._motor)
        else:
            self._advance_core(commands_vector, dist)
        self.t_s += self.config.control_period_s

    def _advance_core(self, commands_vector: np.ndarray, dist: np.ndarray) -> None:
        from mavts_controller.state import VehicleCommand
        n, dt_fc = self.n, self.config.fc_steps * self.h_s
        cmds = []
        for i in range(n):
            c = commands_vector[COMMAND_SIZE * i: COMMAND_SIZE * (i + 1)]
            cmds.append(VehicleCommand(rotation_cmd=c[0:9].reshape(3, 3), body_rate_cmd_rad_s=c[9:12],
                                       thrust_N=float(c[15]), angular_accel_cmd_rad_s2=c[12:15]))
        for _tick in range(self.config.fc_ticks_per_control):
            R, w = self.vehicle_rotations(), self.vehicle_rates()
            speeds = []
            for i in range(n):
                torque = self._core_fcs[i].update(R[i], w[i], cmds[i], dt_fc)
                if self.config.fc.b_hat_max_rad_s2 is not None:  # D5b projection, as in the compiled law
                    self._core_fcs[i].b_a_hat = min(self._core_fcs[i].b_a_hat, self.config.fc.b_hat_max_rad_s2)
                speeds.append(mix_to_rotor_speed(cmds[i].thrust_N, torque, self.config.rotor))
            u = np.concatenate(speeds)
            self._x = self._call(self._x, u, dist, self._act, self._motor)

    # ----------------------------------------------------------------- reading
    @property
    def state_vector(self) -> np.ndarray:
        return self._x.copy()

    def state_is_finite(self) -> bool:
        """True when no entry of the state is NaN or infinite (no copy of the state)."""
        return bool(np.isfinite(self._x).all())

    def set_rigid_body_vector(self, rigid_body: np.ndarray) -> None:
        """Overwrite the rigid-body part of the state (pack_rigid_body_numeric layout), e.g. for ground support."""
        rigid_body = np.asarray(rigid_body, dtype=float).reshape(-1)
        if rigid_body.shape != (self.layout.rb.stop - self.layout.rb.start,):
            raise ValueError(f"rigid_body has {rigid_body.size} entries, expected {self.layout.rb.stop - self.layout.rb.start}")
        self._x[self.layout.rb] = rigid_body

    def position_m(self) -> np.ndarray:
        return self._x[0:3].copy()

    def rotation(self) -> np.ndarray:
        return self._x[3:12].reshape(3, 3).copy()

    def velocity_m_s(self) -> np.ndarray:
        return self._x[12:15].copy()

    def angular_velocity_rad_s(self) -> np.ndarray:
        return self._x[15:18].copy()

    def _vehicle_blocks(self) -> np.ndarray:
        """(n, 12) view of the vehicles' part of the state: R_i row-major (9), then omega_i (3)."""
        return self._x[18:18 + 12 * self.n].reshape(self.n, 12)

    def vehicle_rotations(self) -> np.ndarray:
        """(n, 3, 3) R_i ({O_i} -> {E})."""
        return self._vehicle_blocks()[:, :9].reshape(self.n, 3, 3).copy()

    def vehicle_rates(self) -> np.ndarray:
        """(n, 3) omega_i [rad/s; {O_i}]."""
        return self._vehicle_blocks()[:, 9:12].copy()

    def rotor_speeds_rad_s(self) -> np.ndarray:
        """(n, 4) actual rotor speeds."""
        return self._x[self.layout.rotor].reshape(self.n, ROTORS_PER_VEHICLE).copy()

    def vehicle_thrusts_N(self) -> np.ndarray:
        """(n,) actual thrust magnitudes T_i = k_f sum_j omega_j^2 [N]."""
        return self.config.rotor.thrust_coeff_N_s2 * np.sum(self.rotor_speeds_rad_s() ** 2, axis=1)

    def adaptive_estimates(self) -> np.ndarray:
        """(n,) b_a^* of each FC's adaptive law (26) [rad/s^2]."""
        if self._core_fcs is not None:
            return np.array([fc.b_a_hat for fc in self._core_fcs])
        return self._x[self.layout.b_hat].copy()

    def load_state(self):
        """The measured load state as a ``mavts_controller.state.LoadState`` (perfect sensing)."""
        from mavts_controller.state import LoadState
        x = self._x  # views: LoadState stores read-only copies of its own
        return LoadState(position_m=x[0:3], rotation=x[3:12].reshape(3, 3), velocity_m_s=x[12:15],
                         angular_velocity_rad_s=x[15:18])

    def vehicle_states(self) -> list:
        from mavts_controller.state import VehicleState
        blocks = self._vehicle_blocks()  # views: batch copies them
        return VehicleState.batch(blocks[:, :9].reshape(self.n, 3, 3), blocks[:, 9:12], self.vehicle_thrusts_N())


def commands_to_vector(commands: list) -> np.ndarray:
    """Flatten ``VehicleCommand``s to the plant's command layout (16 per vehicle)."""
    out = np.empty(COMMAND_SIZE * len(commands))
    for i, c in enumerate(commands):
        base = COMMAND_SIZE * i
        out[base:base + 9] = np.asarray(c.rotation_cmd).reshape(9)
        out[base + 9:base + 12] = c.body_rate_cmd_rad_s
        out[base + 12:base + 15] = c.angular_accel_cmd_rad_s2
        out[base + 15] = c.thrust_N
    return out

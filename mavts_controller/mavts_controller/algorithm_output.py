"""Output and diagnostics of ``TubeMpcController`` (Algorithm 1).

``build_output`` allocates the commanded wrench u_0,d (``allocation``),
turns it into per-vehicle commands (45)-(46), and measures every constraint
margin a controls engineer watches: obstacle clearance, tilt band, rate
bound, input sets (U_w for u_0,d, Ū for ū), and the tracking error against
the tube radii of Prop. 2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from mavts_controller.airframe import Airframe, SystemModel
from mavts_controller.allocation import Allocator, vehicle_commands
from mavts_controller.feedback import NominalPoint
from mavts_controller.mpc.configure import TightenedNumbers
from mavts_controller.mpc.types import MpcConstraints, MpcSolution
from mavts_controller.state import LoadReference, LoadState, VehicleCommand, VehicleState
from mavts_controller.tube import TubeRadii
from mavts_controller.wrench_set import WrenchSet

# The commanded body rate omega_d of (23) sent to the vehicles. False: zero.
# True: the finite difference of successive commanded attitudes (one tick late).
# Off because that difference mostly differentiates the feedback's answer to the
# disturbance redrawn every 10 ms: on the paper scenario it makes the vehicles'
# attitude move faster than their commands (median z-axis rate 0.9 vs 0.6 rad/s)
# and destabilises the loop from T_a = 0.061 s; without it the same seeds are
# stable up to T_a = 0.07 s (mavts_controller/docs/nmpc.md, D3c).
BODY_RATE_FEEDFORWARD = False

GUARANTEES = {
    "obstacle_clearance": "the nominal keeps radius + position tube from each obstacle: the load keeps its "
                          "radius only while inside the position tube",
    "load_tilt": "the nominal tilt band is narrowed by the attitude tube: the load stays in the band only "
                 "while inside the attitude tube",
    "angular_rate": "the nominal rate bound is omega_max minus the rate tube: ||omega0|| <= omega_max only "
                    "while inside the rate tube",
    "input_set": "the tube's feedback stays in U_w (so allocates inside U_T) only while the errors are inside "
                 "the tube: u_0,d left U_w",
}
"""What each lost guarantee means (the names of ``ControlDiagnostics.guarantees_lost``)."""


class ControllerSets(Protocol):
    """What ``build_output`` reads of the controller: its model, limits and sets (``TubeMpcController`` has them)."""

    airframe: Airframe
    model: SystemModel
    wrench_set: WrenchSet
    tube: TubeRadii
    tightened: TightenedNumbers
    constraints: MpcConstraints
    allocator: Allocator
    vehicle_fault: VehicleFault | None


@dataclass(frozen=True)
class VehicleFault:
    """The vehicle failure the controller has reconfigured for (``TubeMpcController``).

    Attributes
    ----------
    vehicle : index of the failed vehicle.
    detected_t_s : control time of the tick that confirmed the failure [s].
    capacity : reported / expected thrust seen then [-].
    thrust_fraction : the precomputed case switched to (0 = lost rotors) [-].
    switch_s : wall time the switch of sets and allocation took [s].
    """

    vehicle: int
    detected_t_s: float
    capacity: float
    thrust_fraction: float
    switch_s: float


@dataclass(frozen=True)
class NominalPlan:
    """The nominal trajectory handed from the MPC to the feedback.

    Attributes
    ----------
    t_s : sample time t_k of the plan [s].
    states : (N+1, 18) nominal knots ζ̄(t_k + jδt), consistent with (21)
        under ``inputs`` (re-integrated from ζ̄(t_k)).
    inputs : (N, 6) nominal wrenches ū(t_k + jδt) [N, N·m; {F_c}].
    solution : the NMPC result it came from.
    reference : the goal the plan was solved for.
    """

    t_s: float
    states: np.ndarray
    inputs: np.ndarray
    solution: MpcSolution
    reference: LoadReference


@dataclass(frozen=True)
class ControlDiagnostics:
    """What happened in one ``step`` (all margins: positive = inside).

    Attributes
    ----------
    t_s : call time [s].
    mpc_t_s : sample time of the plan in use [s].
    mpc_status, mpc_success, mpc_iterations, mpc_solve_time_s : of that plan's solve.
    fallback : "none", "shifted_previous" or "terminal_controller".
    terminal_constraint_active : Ω_r × Ω_t imposed in that solve.
    obstacle_clearance_m : min over obstacles of |p0 − c| − r (actual, physical radius) [m].
    nominal_obstacle_clearance_m : same for p̄0 against r + position tube [m].
    tilt_cos : e3ᵀR0e3 of the measured load.
    tilt_margin : distance of tilt_cos to the nearest edge of the paper's band.
    rate_rad_s, rate_margin_rad_s : ‖ω0‖ and ω_max − ‖ω0‖ [rad/s].
    force_N, torque_Nm : commanded wrench u_0,d [N, N·m; {F_c}].
    wrench_margin_h_N, wrench_margin_z_N, wrench_margin_tau_Nm : margins of u_0,d in U_w.
    nominal_margin_h_N, nominal_margin_z_N, nominal_margin_tau_Nm : margins of ū in Ū.
    allocation_feasible : the controller's ``Allocator`` reproduced u_0,d exactly.
    allocation_residual : ‖BΥ − u_0,d‖ [N, N·m mixed norm].
    attitude_error, position_error_m, velocity_error_m_s, rate_error_rad_s :
        tracking errors ‖e‖ = sin θ̃, ‖p̃‖, ‖ṽ‖, ‖ω0 − R0ᵀR̄0ω̄0‖.
    inside_tube : every tracking error within its radius of Prop. 2.
    failed_vehicle : index of the vehicle the sets and allocation exclude or limit (-1: none).
    failed_thrust_fraction : its thrust limit as a fraction of T_m (1: none failed).
    failure_detected_t_s : when the failure was confirmed [s] (NaN: none).
    position_tube_ratio, attitude_tube_ratio, velocity_tube_ratio, rate_tube_ratio : each tracking
        error over its tube radius (> 1: outside that tube).
    guarantees_lost : the constraints whose satisfaction the tube no longer guarantees at this call,
        named as in :data:`GUARANTEES` (empty inside the tube and the input set).
    """

    t_s: float
    mpc_t_s: float
    mpc_status: str
    mpc_success: bool
    mpc_iterations: int
    mpc_solve_time_s: float
    fallback: str
    terminal_constraint_active: bool
    obstacle_clearance_m: float
    nominal_obstacle_clearance_m: float
    tilt_cos: float
    tilt_margin: float
    rate_rad_s: float
    rate_margin_rad_s: float
    force_N: np.ndarray
    torque_Nm: np.ndarray
    wrench_margin_h_N: float
    wrench_margin_z_N: float
    wrench_margin_tau_Nm: float
    nominal_margin_h_N: float
    nominal_margin_z_N: float
    nominal_margin_tau_Nm: float
    allocation_feasible: bool
    allocation_residual: float
    attitude_error: float
    position_error_m: float
    velocity_error_m_s: float
    rate_error_rad_s: float
    inside_tube: bool
    failed_vehicle: int = -1
    failed_thrust_fraction: float = 1.0
    failure_detected_t_s: float = math.nan
    position_tube_ratio: float = 0.0
    attitude_tube_ratio: float = 0.0
    velocity_tube_ratio: float = 0.0
    rate_tube_ratio: float = 0.0
    guarantees_lost: tuple[str, ...] = ()


@dataclass(frozen=True)
class ControlOutput:
    """Result of ``TubeMpcController.step``/``feedback``.

    Attributes
    ----------
    commands : one VehicleCommand per vehicle (attitude R̄_i, body rate, thrust T_i).
    nominal : the nominal point ζ̄(t), ū(t) used by the feedback.
    tube : tube radii of Prop. 2.
    diagnostics : ControlDiagnostics.
    thrust_vectors_N : (n, 3) allocated Υ_i [N; {F_l}].
    """

    commands: list[VehicleCommand]
    nominal: NominalPoint
    tube: "TubeRadii"
    diagnostics: ControlDiagnostics
    thrust_vectors_N: np.ndarray


def _norm(a: np.ndarray) -> float:
    # math on a 3-vector: np.linalg.norm's dispatch costs ~3 µs a call (hot path); the entries
    # as Python floats (one tolist, not three numpy-scalar lookups), same sum in the same order
    x, y, z = a.tolist()
    return math.sqrt(x * x + y * y + z * z)


def _lost_guarantees(errors: dict[str, float], tube: TubeRadii,
                     wrench_margins: tuple[float, float, float]) -> tuple[str, ...]:
    """The names of :data:`GUARANTEES` that do not hold for these errors and margins (outside the tube).

    The velocity tube guards no constraint of its own: it bounds how fast the position error grows, so
    leaving it shows up as a position-tube excursion one step later.
    """
    lost = []
    if errors["position_error_m"] > tube.position_m:
        lost.append("obstacle_clearance")
    if errors["attitude_error"] > tube.attitude_error:
        lost.append("load_tilt")
    if errors["rate_error_rad_s"] > tube.angular_velocity_rad_s:
        lost.append("angular_rate")
    if min(wrench_margins) < 0.0:
        lost.append("input_set")
    return tuple(lost)


def _yaw_of(R: np.ndarray) -> float:
    """Heading of the load's x axis in {E} [rad] (vehicles keep the load's yaw)."""
    return float(math.atan2(R[1, 0], R[0, 0]))


def build_output(ctrl: ControllerSets, load_state: LoadState,
                 vehicle_states: Sequence[VehicleState], nominal: NominalPoint,
                 F_0d: np.ndarray, tau_0d: np.ndarray, plan: NominalPlan,
                 t_s: float, previous: tuple[float, list[VehicleCommand]] | None
                 ) -> ControlOutput:
    """Allocate, command and measure margins (see module docstring).

    ``previous`` = (time [s], commands) of the last call: with
    ``BODY_RATE_FEEDFORWARD`` the commanded body rate is the finite difference
    of the commanded attitudes (else zero).
    """
    del vehicle_states  # the allocation is open-loop in the vehicles' attitude ((45)-(46))
    alloc = ctrl.allocator.allocate(F_0d, tau_0d)
    yaw = _yaw_of(load_state.rotation)
    if BODY_RATE_FEEDFORWARD and previous is not None and t_s - previous[0] > 0.0:
        commands = vehicle_commands(alloc, load_state.rotation, yaw, previous[1],
                                    t_s - previous[0])
    else:
        commands = vehicle_commands(alloc, load_state.rotation, yaw)
    fault = ctrl.vehicle_fault
    if fault is not None and fault.thrust_fraction > 0.0:
        # a weakened vehicle gives thrust_fraction of its command: ask for the allocated thrust / fraction
        c = commands[fault.vehicle]
        commands[fault.vehicle] = VehicleCommand.trusted(c.rotation_cmd, c.body_rate_cmd_rad_s,
                                                         c.thrust_N / fault.thrust_fraction)
    c = ctrl.constraints
    ws = ctrl.wrench_set
    tight = ctrl.tightened
    lim = ctrl.airframe.limits
    tube = ctrl.tube
    p0, R0 = load_state.position_m, load_state.rotation
    clear = min((_norm(p0 - ob.centre_m) - ob.radius_m for ob in c.obstacles),
                default=math.inf)
    nclear = min((_norm(nominal.position_m - ob.centre_m) - ob.radius_m
                  - c.obstacle_inflation_m for ob in c.obstacles), default=math.inf)
    tilt = float(R0[2, 2])
    rate = _norm(load_state.angular_velocity_rad_s)
    F_bar, tau_bar = nominal.force_N, nominal.torque_Nm
    Q = R0.T @ nominal.rotation
    # so3.attitude_error(R0, R̄0) = ½(Q − Qᵀ)^∨, written out for speed
    e = 0.5 * np.array([Q[2, 1] - Q[1, 2], Q[0, 2] - Q[2, 0], Q[1, 0] - Q[0, 1]])
    errors = {
        "attitude_error": _norm(e),
        "position_error_m": _norm(p0 - nominal.position_m),
        "velocity_error_m_s": _norm(load_state.velocity_m_s - nominal.velocity_m_s),
        "rate_error_rad_s": _norm(load_state.angular_velocity_rad_s
                                  - Q @ nominal.angular_velocity_rad_s),
    }
    inside = (errors["attitude_error"] <= tube.attitude_error
              and errors["position_error_m"] <= tube.position_m
              and errors["velocity_error_m_s"] <= tube.velocity_m_s
              and errors["rate_error_rad_s"] <= tube.angular_velocity_rad_s)
    wrench_margins = (ws.F_m_h_N - math.hypot(F_0d[0], F_0d[1]), ws.F_m_z_N - abs(F_0d[2] + ws.F_z_centre_N),
                      ws.tau_m_Nm - _norm(tau_0d))
    lost = () if inside and min(wrench_margins) >= 0.0 else _lost_guarantees(errors, tube, wrench_margins)
    sol = plan.solution
    diag = ControlDiagnostics(
        t_s=float(t_s), mpc_t_s=plan.t_s, mpc_status=sol.status, mpc_success=sol.success,
        mpc_iterations=sol.iterations, mpc_solve_time_s=sol.solve_time_s,
        fallback=sol.fallback, terminal_constraint_active=sol.terminal_constraint_active,
        obstacle_clearance_m=clear, nominal_obstacle_clearance_m=nclear,
        tilt_cos=tilt, tilt_margin=min(tilt - lim.tilt_cos_min, lim.tilt_cos_max - tilt),
        rate_rad_s=rate, rate_margin_rad_s=lim.omega_max_rad_s - rate,
        force_N=np.asarray(F_0d, float).copy(), torque_Nm=np.asarray(tau_0d, float).copy(),
        wrench_margin_h_N=wrench_margins[0], wrench_margin_z_N=wrench_margins[1],
        wrench_margin_tau_Nm=wrench_margins[2],
        nominal_margin_h_N=tight.F_bar_m_h_N - math.hypot(F_bar[0], F_bar[1]),
        nominal_margin_z_N=tight.F_bar_m_z_N - abs(F_bar[2] + tight.F_z_centre_N),
        nominal_margin_tau_Nm=tight.tau_bar_m_Nm - _norm(tau_bar),
        allocation_feasible=bool(alloc.feasible), allocation_residual=float(np.linalg.norm(alloc.residual)),
        inside_tube=bool(inside), position_tube_ratio=errors["position_error_m"] / tube.position_m,
        attitude_tube_ratio=errors["attitude_error"] / tube.attitude_error,
        velocity_tube_ratio=errors["velocity_error_m_s"] / tube.velocity_m_s,
        rate_tube_ratio=errors["rate_error_rad_s"] / tube.angular_velocity_rad_s, guarantees_lost=lost, **errors,
        **({} if fault is None else {"failed_vehicle": fault.vehicle, "failed_thrust_fraction": fault.thrust_fraction,
                                     "failure_detected_t_s": fault.detected_t_s}))
    return ControlOutput(commands=list(commands), nominal=nominal, tube=tube, diagnostics=diag,
                         thrust_vectors_N=np.asarray(alloc.thrust_vectors_N, float))

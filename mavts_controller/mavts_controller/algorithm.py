"""Algorithm 1 of the paper as one object: ``TubeMpcController``.

``step(load_state, vehicle_states, reference, t_s)`` runs

* at the MPC samples t_k = t_0 + kδt: the nominal NMPC (42) from the nominal
  state ζ̄(t_k) (initialised ζ̄(0) = ζ(0), the measured state, then carried
  along the nominal trajectory, Algorithm 1 step 8);
* at every call: the nominal point ζ̄(t), ū(t) at the call time, the
  ancillary feedback (32)-(34) (``feedback``), the allocation to thrust
  vectors and the attitude/thrust commands (45)-(46) (``allocation``).

The nominal between samples is the exact solution of the nominal dynamics
(21) under the MPC's zero-order-hold input ū(t_k + jδt) started from ζ̄(t_k)
(RK4 over the elapsed time), i.e. the MPC's predicted trajectory in
continuous time rather than a linear interpolation of its knots, so ζ̄(t)
always satisfies (21) (the tube argument of Prop. 2 needs that).

For a ROS node, the split API ``solve_mpc`` (MPC thread) and ``feedback``
(feedback timer) hand the nominal plan over atomically: a new plan replaces
the old one under a lock, and a late solve never blocks ``feedback``, which
keeps following the latest plan (up to its horizon, then the terminal law).
Nothing depends on wall-clock time except the measured solve time.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from mavts_controller import mpc_setup
from mavts_controller import nmpc_model as nm
from mavts_controller.airframe import Airframe, build_system_model
from mavts_controller.algorithm_output import ControlDiagnostics, ControlOutput, build_output
from mavts_controller.feedback import NominalPoint, ancillary_wrench
from mavts_controller.nmpc import NominalMpc, state_vector
from mavts_controller.nmpc_types import MpcConfig, MpcSolution, Obstacle
from mavts_controller.so3 import project_to_so3
from mavts_controller.state import LoadReference, LoadState, VehicleState
from mavts_controller.terminal import terminal_levels
from mavts_controller.tube import compute_tube
from mavts_controller.wrench_set import admissible_wrench_set

SAMPLE_TIME_TOLERANCE_S = 1e-9
"""A call at t_s ≥ t_next − this solves the MPC (float round-off of k·δt)."""

__all__ = ["TubeMpcController", "NominalPlan", "ControlOutput", "ControlDiagnostics"]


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


class TubeMpcController:
    """Hierarchical tube-based MPC, outer loop of Algorithm 1.

    Parameters
    ----------
    airframe : Airframe
        Geometry, masses, limits, gains, ``mpc`` section.
    obstacles : sequence of Obstacle
        Spherical obstacles (physical radii; the position tube is added).
    mpc_config : MpcConfig, optional
        Overrides the airframe's ``mpc`` section (horizon, solver, ...).

    Raises
    ------
    ValueError
        From the tube (Prop. 2 gain conditions), the wrench set or the
        settings; and from the first ``step``/``solve_mpc`` when the initial
        or goal state is outside the admissible set.
    """

    def __init__(self, airframe: Airframe, obstacles: Sequence[Obstacle] = (),
                 mpc_config: MpcConfig | None = None) -> None:
        self.airframe = airframe
        self.model = build_system_model(airframe)
        self.wrench_set = admissible_wrench_set(self.model, airframe)
        self.tube = compute_tube(self.model, airframe, self.wrench_set)
        self.tightened = mpc_setup.tightened_numbers(self.model, airframe, self.wrench_set,
                                                     self.tube)
        self.weights = mpc_setup.mpc_weights(airframe)
        self.nominal_model = mpc_setup.nominal_model(self.model)
        self._M_inv = np.linalg.inv(self.nominal_model.M_t_kg_m2)
        config = mpc_config if mpc_config is not None else mpc_setup.mpc_config(airframe)
        obstacles = tuple(obstacles)
        if config.obstacle_slots < len(obstacles):
            config = replace(config, obstacle_slots=len(obstacles))
        eps_r, eps_t = terminal_levels(self.model, airframe, self.wrench_set, self.tube,
                                       self.tightened, self.weights)
        self.constraints = mpc_setup.mpc_constraints(airframe, self.tightened, eps_r, eps_t,
                                                     obstacles)
        self.mpc = NominalMpc(self.nominal_model, self.constraints, self.weights, config)
        self._lock = threading.Lock()
        self._plan: NominalPlan | None = None
        self._reference: LoadReference | None = None
        self._next_sample_s = -math.inf
        self._last_commands: tuple[float, list] | None = None

    # ---------------------------------------------------------------- control
    @property
    def sample_s(self) -> float:
        """MPC sample time δt [s]."""
        return self.mpc.config.sample_s

    @property
    def plan(self) -> NominalPlan | None:
        """The latest nominal plan (None before the first solve)."""
        return self._plan

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Replace the obstacles at run time (at most ``obstacle_slots``; no rebuild)."""
        constraints = replace(self.constraints, obstacles=tuple(obstacles))
        self.mpc.set_constraints(constraints)
        self.constraints = constraints

    def reset(self) -> None:
        """Forget the nominal: the next solve re-initialises ζ̄ = ζ."""
        with self._lock:
            self._plan = None
            self._reference = None
            self._next_sample_s = -math.inf
            self._last_commands = None
        self.mpc.reset()

    def mpc_due(self, t_s: float) -> bool:
        """True when ``t_s`` [s] has reached the next MPC sample time."""
        return t_s >= self._next_sample_s - SAMPLE_TIME_TOLERANCE_S

    def step(self, load_state: LoadState, vehicle_states: Sequence[VehicleState],
             reference: LoadReference, t_s: float) -> ControlOutput:
        """One call of Algorithm 1 at time ``t_s`` [s] (call at the feedback rate).

        Solves the MPC when ``t_s`` reaches the next sample time, then runs the
        feedback and the allocation.
        """
        if self.mpc_due(t_s):
            self.solve_mpc(load_state, reference, t_s)
        return self.feedback(load_state, vehicle_states, t_s)

    def solve_mpc(self, load_state: LoadState, reference: LoadReference, t_s: float) -> MpcSolution:
        """Solve the NMPC at t_k = ``t_s`` and publish the new plan atomically.

        The nominal initial state is ζ̄(t_k) from the current plan, or the
        measured ``load_state`` when there is none (Algorithm 1's
        initialisation, validated against the admissible set).
        """
        plan = self._plan
        if reference is not self._reference:
            # the goal must lie in the nominal (tightened) set, Remark 3
            self.mpc.check_admissible(
                nm.pack_state(reference.position_m, reference.rotation, np.zeros(3), np.zeros(3)),
                "reference")
        if plan is None:
            lim = self.airframe.limits
            self.mpc.check_admissible(load_state, "load_state",
                                      (lim.tilt_cos_min, lim.tilt_cos_max), lim.omega_max_rad_s)
            x0 = state_vector(load_state)
        else:
            x0 = self._nominal_state(plan, t_s)[0]
        x0[nm.ROT] = project_to_so3(x0[nm.ROT].reshape(3, 3)).reshape(9)
        solution = self.mpc.solve(x0, reference, t_s)
        states = self._integrate(x0, solution.inputs)
        new_plan = NominalPlan(float(t_s), states, solution.inputs, solution, reference)
        with self._lock:
            self._plan = new_plan
            self._reference = reference
            self._next_sample_s = float(t_s) + self.sample_s
        return solution

    def adopt_plan(self, plan: NominalPlan, reference: LoadReference) -> None:
        """Use a plan solved elsewhere (e.g. by ``mpc_worker.MpcWorker``) for the feedback.

        Same hand-over as :meth:`solve_mpc`'s own: atomic, and a plan older than
        the one in use is ignored (results can only arrive in order, but a
        reset may leave one in flight).
        """
        with self._lock:
            if self._plan is not None and plan.t_s < self._plan.t_s:
                return
            self._plan = plan
            self._reference = reference
            self._next_sample_s = float(plan.t_s) + self.sample_s

    def feedback(self, load_state: LoadState, vehicle_states: Sequence[VehicleState],
                 t_s: float) -> ControlOutput:
        """Ancillary feedback (32)-(34) + allocation + (45)-(46) at ``t_s`` [s].

        Raises
        ------
        RuntimeError
            If no MPC solve has happened yet.
        """
        with self._lock:
            plan = self._plan
        if plan is None:
            raise RuntimeError("feedback() before the first solve_mpc(): no nominal yet")
        x_bar, u_bar = self._nominal_state(plan, t_s)
        nominal = self._nominal_point(x_bar, u_bar)
        F_0d, tau_0d = ancillary_wrench(load_state, nominal, self.model, self.airframe.gains)
        out = build_output(self, load_state, vehicle_states, nominal, F_0d, tau_0d, plan, t_s,
                           self._last_commands)
        self._last_commands = (float(t_s), out.commands)
        return out

    # ---------------------------------------------------------------- nominal
    def _integrate(self, x0: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        m = self.nominal_model
        xs = [x0]
        for u in inputs:
            x = nm.rk4_numpy(xs[-1], u, self.sample_s, m.m_t_kg, m.M_t_kg_m2,
                             m.gravity_m_s2, self._M_inv)
            x[nm.ROT] = project_to_so3(x[nm.ROT].reshape(3, 3)).reshape(9)
            xs.append(x)
        return np.array(xs)

    def _nominal_state(self, plan: NominalPlan, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """ζ̄(t), ū(t) of a plan at time t (ZOH inputs, exact (21) flow)."""
        m = self.nominal_model
        elapsed = max(0.0, float(t_s) - plan.t_s)
        N = plan.inputs.shape[0]
        j = min(int(math.floor(elapsed / self.sample_s + SAMPLE_TIME_TOLERANCE_S)), N)
        if j >= N:  # past the horizon (MPC late): follow the terminal law, δt steps
            x = plan.states[N].copy()
            tail = elapsed - N * self.sample_s
            ref = plan.reference
            u = self.mpc.terminal_input(x, ref.position_m, ref.rotation)
            while tail > SAMPLE_TIME_TOLERANCE_S:
                h = min(tail, self.sample_s)
                x = nm.rk4_numpy(x, u, h, m.m_t_kg, m.M_t_kg_m2, m.gravity_m_s2, self._M_inv)
                tail -= h
                u = self.mpc.terminal_input(x, ref.position_m, ref.rotation)
            return x, u
        u = plan.inputs[j]
        x = plan.states[j].copy()
        ds = elapsed - j * self.sample_s
        if ds > SAMPLE_TIME_TOLERANCE_S:
            x = nm.rk4_numpy(x, u, ds, m.m_t_kg, m.M_t_kg_m2, m.gravity_m_s2, self._M_inv)
        return x, u

    def _nominal_point(self, x: np.ndarray, u: np.ndarray) -> NominalPoint:
        # no re-projection here: the knots are on SO(3) (projected when the plan
        # is made) and RK4 over < δt leaves them off by < 1e-7
        p, R, v, w = nm.unpack_state(x)
        # only the ω rows of (21) are needed here
        w_dot = nm.angular_accel_numpy(w, u[nm.TORQUE], self.nominal_model.M_t_kg_m2, self._M_inv)
        return NominalPoint(position_m=p, rotation=R, velocity_m_s=v, angular_velocity_rad_s=w,
                            force_N=u[nm.FORCE].copy(), torque_Nm=u[nm.TORQUE].copy(),
                            angular_accel_rad_s2=w_dot)

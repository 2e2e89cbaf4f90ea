"""Small load-only simulator for closed-loop tests of Algorithm 1.

The rigid-body load dynamics (6), (10) of the whole system driven by a wrench
``u_0`` [N, N·m; {F_c}] plus bounded disturbances, integrated with RK4 at a
fixed step. This is *not* the plant (vehicles, rotors, actuator dynamics,
flapping live in ``mavts_plant``); it checks the outer loop on the model it
was designed for, with the paper's disturbances d ~ U(−1, 1) per component
read as accelerations (PAPER-NOTES 8) and redrawn every step.

Frames: p0, v0 in {E} (z down, gravity +e3); ω0 in {F_l}.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mavts_controller.mpc import model as nm
from mavts_controller.so3 import project_to_so3
from mavts_controller.state import LoadState

DEFAULT_DISTURBANCE_M_S2 = 1.0
"""Half-width of the uniform per-component disturbance (paper: U(−1, 1))."""


@dataclass(frozen=True)
class NominalSimSettings:
    """Simulator settings.

    Attributes
    ----------
    step_s : integration step = disturbance redraw period [s].
    translational_disturbance_m_s2 : half-width a of d_t ~ U(−a, a)³ [m/s²; {E}].
    rotational_disturbance_rad_s2 : half-width of d_r ~ U(−a, a)³ [rad/s²; {F_l}].
    seed : seed of ``numpy.random.default_rng``.
    """

    step_s: float = 0.01
    translational_disturbance_m_s2: float = DEFAULT_DISTURBANCE_M_S2
    rotational_disturbance_rad_s2: float = DEFAULT_DISTURBANCE_M_S2
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.step_s > 0.0:
            raise ValueError(f"step_s must be > 0, got {self.step_s}")
        for name in ("translational_disturbance_m_s2", "rotational_disturbance_rad_s2"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")


class NominalLoadSim:
    """Integrates (6), (10) with a held wrench and bounded disturbances.

    Parameters
    ----------
    m_t_kg, M_t_kg_m2, gravity_m_s2 : system constants (8).
    initial : the initial load state.
    settings : step, disturbance and seed.
    """

    def __init__(self, m_t_kg: float, M_t_kg_m2: np.ndarray, gravity_m_s2: float,
                 initial: LoadState, settings: NominalSimSettings | None = None) -> None:
        self.settings = settings if settings is not None else NominalSimSettings()
        self._m = float(m_t_kg)
        self._M = np.asarray(M_t_kg_m2, dtype=float)
        self._g = float(gravity_m_s2)
        self._rng = np.random.default_rng(self.settings.seed)
        self._x = nm.pack_state(initial.position_m, initial.rotation, initial.velocity_m_s,
                                initial.angular_velocity_rad_s)
        self.t_s = 0.0

    @property
    def state(self) -> LoadState:
        """Current load state (rotation re-projected onto SO(3))."""
        p, R, v, w = nm.unpack_state(self._x)
        return LoadState(p, R, v, w)

    def step(self, force_N: np.ndarray, torque_Nm: np.ndarray) -> LoadState:
        """Advance one step with the wrench held; returns the new state.

        Notes
        -----
        The disturbance enters as ``m_t d_t`` in {E} and ``M_t d_r`` in
        {F_l}, i.e. as accelerations, converted to an equivalent body wrench
        so that the RK4 of ``nmpc_model`` can be reused: ``ΔF = m_t R0ᵀ d_t``
        (frozen over the step at its start attitude) and ``Δτ = M_t d_r``.
        """
        s = self.settings
        d_t = self._rng.uniform(-1.0, 1.0, 3) * s.translational_disturbance_m_s2
        d_r = self._rng.uniform(-1.0, 1.0, 3) * s.rotational_disturbance_rad_s2
        R = self._x[nm.ROT].reshape(3, 3)
        u = np.concatenate([np.asarray(force_N, float) + self._m * R.T @ d_t,
                            np.asarray(torque_Nm, float) + self._M @ d_r])
        x = nm.rk4_numpy(self._x, u, s.step_s, self._m, self._M, self._g)
        x[nm.ROT] = project_to_so3(x[nm.ROT].reshape(3, 3)).reshape(9)
        self._x = x
        self.t_s += s.step_s
        return self.state


PAPER_START_POSITION_M = np.array([2.0, 0.0, 10.0])
"""p0(0) = (2 + z1, z2, 10 + z3) with z ~ U(0, 1) (sec. 5.1.1) [m; {E}]."""
PAPER_START_TILT_ROTVEC = 0.4 * np.array([1.0, 1.0, 0.0])
"""R0(0) = exp(ψ ê3) exp(0.4 (1, 1, 0)^); ψ ~ U(−π, π) (PAPER-NOTES 5)."""
PAPER_GOAL_ROTVEC = -0.6 * np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
"""R0,d = exp(−0.6 (1/√2, 1/√2, 0)^), p0,d = 0 (sec. 5.1.1)."""
PAPER_OBSTACLE_RADIUS_M = 1.5


@dataclass(frozen=True)
class PaperScenario:
    """Initial state, goal and obstacle of the paper's simulation (sec. 5.1.1).

    Attributes
    ----------
    seed : seed that drew the offsets and the yaw.
    initial : load at rest at the drawn pose.
    goal_position_m, goal_rotation : the goal (p = 0, R = exp(−0.6 (1,1,0)/√2 ^)).
    obstacle_centre_m, obstacle_radius_m : sphere at p0(0)/2, radius 1.5 m.
    """

    seed: int
    initial: LoadState
    goal_position_m: np.ndarray
    goal_rotation: np.ndarray
    obstacle_centre_m: np.ndarray
    obstacle_radius_m: float


def paper_scenario(seed: int) -> PaperScenario:
    """Draw the paper's initial configuration with ``default_rng(seed)``."""
    from mavts_controller.so3 import exp_so3

    rng = np.random.default_rng(seed)
    p0 = PAPER_START_POSITION_M + rng.uniform(0.0, 1.0, 3)
    yaw = rng.uniform(-np.pi, np.pi)
    R0 = exp_so3(np.array([0.0, 0.0, yaw])) @ exp_so3(PAPER_START_TILT_ROTVEC)
    initial = LoadState(p0, R0, np.zeros(3), np.zeros(3))
    return PaperScenario(seed=seed, initial=initial, goal_position_m=np.zeros(3),
                         goal_rotation=exp_so3(PAPER_GOAL_ROTVEC),
                         obstacle_centre_m=p0 / 2.0, obstacle_radius_m=PAPER_OBSTACLE_RADIUS_M)


@dataclass(frozen=True)
class ClosedLoopLog:
    """Per-call record of a closed-loop run (arrays over the feedback calls).

    Attributes
    ----------
    seed : scenario seed; ``settings.seed`` is the disturbance seed.
    t_s, position_m (k, 3), tilt_cos, rate_rad_s, clearance_m (COM to the
    obstacle surface), attitude_error, position_error_m, velocity_error_m_s,
    rate_error_rad_s (tracking errors), inside_tube (bool), fallback (str),
    feedback_time_s (wall time of feedback + allocation per call) and
    mpc_solve_time_s (one entry per MPC sample).
    final_position_error_m, final_angle_rad : distance to the goal at the end.
    """

    seed: int
    settings: NominalSimSettings
    t_s: np.ndarray
    position_m: np.ndarray
    tilt_cos: np.ndarray
    rate_rad_s: np.ndarray
    clearance_m: np.ndarray
    attitude_error: np.ndarray
    position_error_m: np.ndarray
    velocity_error_m_s: np.ndarray
    rate_error_rad_s: np.ndarray
    inside_tube: np.ndarray
    fallback: tuple[str, ...]
    feedback_time_s: np.ndarray
    mpc_solve_time_s: np.ndarray
    final_position_error_m: float
    final_angle_rad: float


def run_closed_loop(controller: object, scenario: PaperScenario, duration_s: float,
                    settings: NominalSimSettings | None = None) -> ClosedLoopLog:
    """Run Algorithm 1 (``controller.step``) on the load-only model.

    The inner loop is taken as ideal (vehicle states = their commands) and the
    load receives the wrench ``B Υ`` of the allocated thrust vectors, i.e.
    the commanded wrench through the allocation. The controller is called at
    the simulator step (the feedback rate); it solves its MPC at its own
    sample times.
    """
    import time

    from mavts_controller.so3 import log_so3
    from mavts_controller.state import LoadReference, VehicleState

    settings = settings if settings is not None else NominalSimSettings()
    model = controller.model  # type: ignore[attr-defined]
    sim = NominalLoadSim(model.m_t_kg, model.M_t_kg_m2, model.gravity_m_s2, scenario.initial,
                         settings)
    reference = LoadReference(scenario.goal_position_m, scenario.goal_rotation)
    vehicles = [VehicleState(np.eye(3), np.zeros(3), 0.0) for _ in range(model.n)]
    rows: dict[str, list] = {k: [] for k in (
        "t_s", "position_m", "tilt_cos", "rate_rad_s", "clearance_m", "attitude_error",
        "position_error_m", "velocity_error_m_s", "rate_error_rad_s", "inside_tube",
        "fallback", "feedback_time_s")}
    solve_times = []
    steps = int(round(duration_s / settings.step_s))
    state = sim.state
    for _ in range(steps):
        t = sim.t_s
        solving = controller.mpc_due(t)  # type: ignore[attr-defined]
        start = time.perf_counter()
        if solving:
            controller.solve_mpc(state, reference, t)  # type: ignore[attr-defined]
            mid = time.perf_counter()
            solve_times.append(controller.plan.solution.solve_time_s)  # type: ignore[attr-defined]
        else:
            mid = start
        out = controller.feedback(state, vehicles, t)  # type: ignore[attr-defined]
        rows["feedback_time_s"].append(time.perf_counter() - mid)
        d = out.diagnostics
        for key in ("tilt_cos", "rate_rad_s", "attitude_error", "position_error_m",
                    "velocity_error_m_s", "rate_error_rad_s", "inside_tube", "fallback"):
            rows[key].append(getattr(d, key))
        rows["clearance_m"].append(d.obstacle_clearance_m)
        rows["t_s"].append(t)
        rows["position_m"].append(state.position_m.copy())
        vehicles = [VehicleState(c.rotation_cmd, np.zeros(3), c.thrust_N) for c in out.commands]
        u = model.B @ np.asarray(out.thrust_vectors_N, float).reshape(-1)
        state = sim.step(u[0:3], u[3:6])
    final_p = float(np.linalg.norm(state.position_m - scenario.goal_position_m))
    final_a = float(np.linalg.norm(log_so3(scenario.goal_rotation.T @ state.rotation)))
    arrays = {k: np.array(v) for k, v in rows.items() if k != "fallback"}
    return ClosedLoopLog(seed=scenario.seed, settings=settings, fallback=tuple(rows["fallback"]),
                         mpc_solve_time_s=np.array(solve_times), final_position_error_m=final_p,
                         final_angle_rad=final_a, **arrays)

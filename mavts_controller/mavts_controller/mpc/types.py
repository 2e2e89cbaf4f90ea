"""Settings and result types of the nominal NMPC (42).

Frozen dataclasses with validation (``ValueError`` naming field, value and
bound). They hold plain numbers, so ``nmpc`` does not depend on how the
airframe, tube and terminal sets were computed; ``algorithm`` fills them from
``airframe``, ``tube`` and ``terminal``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

SOLVERS = ("sqp_hpipm", "ipopt")
"""``sqp_hpipm``: Gauss-Newton SQP / real-time iteration with HPIPM (fast,
default; compiled when gcc exists, else CasADi's VM). ``ipopt``: IPOPT, no
code generation (robust reference solver, not real time)."""
FALLBACKS = ("none", "shifted_previous", "terminal_controller")
"""What a solution's input trajectory comes from (see ``NominalMpc.solve``)."""


def _finite(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value}")
    return v


def _positive(name: str, value: float) -> float:
    v = _finite(name, value)
    if v <= 0.0:
        raise ValueError(f"{name} must be > 0, got {v} (bound > 0)")
    return v


@dataclass(frozen=True)
class NominalModel:
    """Constants of the nominal dynamics (21).

    Attributes
    ----------
    m_t_kg : total mass m_t (8) [kg].
    M_t_kg_m2 : (3, 3) inertia M_t (8) about the system COM [kg·m²; {F_c}].
    gravity_m_s2 : g [m/s²] along +e3 of {E} (z down).
    """

    m_t_kg: float
    M_t_kg_m2: np.ndarray
    gravity_m_s2: float = 9.81

    def __post_init__(self) -> None:
        _positive("m_t_kg", self.m_t_kg)
        _positive("gravity_m_s2", self.gravity_m_s2)
        M = np.array(self.M_t_kg_m2, dtype=float)
        if M.shape != (3, 3) or not np.allclose(M, M.T) or np.linalg.eigvalsh(M).min() <= 0:
            raise ValueError(f"M_t_kg_m2 must be a symmetric positive definite (3, 3) matrix, "
                             f"got {M.tolist()}")
        M.setflags(write=False)
        object.__setattr__(self, "M_t_kg_m2", M)


@dataclass(frozen=True)
class Obstacle:
    """A spherical obstacle: centre [m; {E}] and physical radius [m]."""

    centre_m: np.ndarray
    radius_m: float

    def __post_init__(self) -> None:
        c = np.array(self.centre_m, dtype=float).reshape(3)
        if not np.all(np.isfinite(c)):
            raise ValueError(f"obstacle centre_m must be finite, got {c.tolist()}")
        c.setflags(write=False)
        object.__setattr__(self, "centre_m", c)
        _positive("obstacle radius_m", self.radius_m)


@dataclass(frozen=True)
class MpcWeights:
    """Cost weights and terminal-law gains of (42), Props. 3-4.

    Attributes
    ----------
    q11, q12, r1 : N_r = q11‖e_R‖² + q12‖ω + k6 e_R‖² + r1‖τ‖² [1/s, 1/s, 1/(N²m²s)].
    q21, q22, r2 : N_t = q21‖p_e‖² + q22‖v + k8 p_e‖² + r2‖F + m_t Rᵀg e3‖².
    h11 : V_r = ½tr(I − R_dᵀR) + ½h11‖ω + k6 e_R‖².
    h21, h22 : V_t = ½(h21‖p_e‖² + h22‖v + k8 p_e‖²).
    k6, k7, k8, k9 : terminal laws (47), (48), (51), (52) [1/s].
    slack_quadratic, slack_linear : penalty ½ρ₂s² + ρ₁s of the soft state
        constraints (tilt, rate, obstacles, terminal set); ρ₁ large makes the
        penalty exact (no violation while a feasible plan exists).
    """

    q11: float
    q12: float
    r1: float
    q21: float
    q22: float
    r2: float
    h11: float
    h21: float
    h22: float
    k6: float
    k7: float
    k8: float
    k9: float
    slack_quadratic: float = 100.0
    slack_linear: float = 1000.0

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            _positive(f"weights.{name}", getattr(self, name))


@dataclass(frozen=True)
class MpcConstraints:
    """Tightened constraint sets (43), (44) and terminal levels seen by the NMPC.

    Attributes
    ----------
    tilt_cos_min, tilt_cos_max : band a ≤ e3ᵀR̄0e3 ≤ b imposed on the nominal.
    omega_max_rad_s : ω̄max, bound on ‖ω̄0‖ [rad/s; {F_l}] (tightened).
    force_h_centre_N : (2,) centre of the S̄5 disc in (F̄x, F̄y) [N; {F_c}].
    force_h_radius_N : F̄m,h, radius of that disc [N].
    force_z_min_N, force_z_max_N : interval of F̄z [N; {F_c}, z down, so
        negative = lifting].
    torque_max_Nm : τ̄m, radius of S̄7 [N·m].
    eps_r : level ε_r of Ω_r = {V_r ≤ ε_r} (Prop. 3).
    eps_t : level ε_t of Ω_t = {V_t ≤ ε_t²} (Prop. 4).
    obstacles : spheres to avoid (physical radii).
    obstacle_inflation_m : added to every radius: the position tube (43).
    """

    tilt_cos_min: float
    tilt_cos_max: float
    omega_max_rad_s: float
    force_h_centre_N: np.ndarray
    force_h_radius_N: float
    force_z_min_N: float
    force_z_max_N: float
    torque_max_Nm: float
    eps_r: float
    eps_t: float
    obstacles: tuple[Obstacle, ...] = ()
    obstacle_inflation_m: float = 0.0

    def __post_init__(self) -> None:
        a = _finite("tilt_cos_min", self.tilt_cos_min)
        b = _finite("tilt_cos_max", self.tilt_cos_max)
        if not (-1.0 <= a < b <= 1.0):
            raise ValueError(f"tilt band must satisfy -1 <= tilt_cos_min < tilt_cos_max <= 1, "
                             f"got [{a}, {b}]")
        _positive("omega_max_rad_s", self.omega_max_rad_s)
        c = np.array(self.force_h_centre_N, dtype=float).reshape(2)
        c.setflags(write=False)
        object.__setattr__(self, "force_h_centre_N", c)
        _positive("force_h_radius_N (tightened F_m,h - Delta_F)", self.force_h_radius_N)
        lo = _finite("force_z_min_N", self.force_z_min_N)
        hi = _finite("force_z_max_N", self.force_z_max_N)
        if not lo < hi:
            raise ValueError(f"force_z_min_N ({lo}) must be < force_z_max_N ({hi})")
        _positive("torque_max_Nm (tightened tau_m - Delta_tau)", self.torque_max_Nm)
        _positive("eps_r", self.eps_r)
        _positive("eps_t", self.eps_t)
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        for ob in self.obstacles:
            if not isinstance(ob, Obstacle):
                raise TypeError(f"obstacles must hold Obstacle, got {type(ob).__name__}")
        if _finite("obstacle_inflation_m", self.obstacle_inflation_m) < 0.0:
            raise ValueError(f"obstacle_inflation_m must be >= 0, got {self.obstacle_inflation_m}")


BUDGET_CLOCKS = ("wall", "cpu")
TILT_ENTRY_EDGES = ("both", "near")


@dataclass(frozen=True)
class MpcConfig:
    """Structure and solver settings (fixed at build time).

    Attributes
    ----------
    horizon_steps : N (paper: 0.7 s / 0.1 s = 7; 20 supported).
    sample_s : δt [s] (paper 0.1 s).
    solver : one of ``SOLVERS``.
    codegen : compile the SQP's QP-data function to C (cached).
    sqp_iterations : at most this many SQP iterations per warm sample; 1 =
        real-time iteration; more = iterate until converged (``step_tolerance``)
        or until the next iteration would not fit the time budget.
    first_solve_iterations : SQP iterations of a cold start.
    step_tolerance : the SQP is converged (and stops) when ‖Δw‖∞ is below
        this (mixed units: N, N·m, m, m/s, rad/s and rotation entries).
    qp_tolerance : HPIPM residual tolerances (first SQP iteration).
    regularization : diagonal added to the Gauss-Newton Hessian.
    input_damping : proximal weight on wrench steps of the first SQP
        iteration (see ``GaussNewtonSqp``).
    refinement_damping, refinement_qp_tolerance : input damping and HPIPM
        tolerance of the SQP iterations after the first (``None``: as the
        first); a converged solve needs 0 and 1e-6 (docs/nmpc.md D6).
    time_budget_s : a warm solve stops iterating when the next SQP iteration
        would end after this (status ``iteration_budget``), and a solve slower
        than this is treated as failed (fallback); ``None`` means
        ``sample_s``; ``math.inf`` disables both.
    obstacle_slots : obstacles the problem is built for (unused slots are
        parked far away; more obstacles need a rebuild).
    ipopt_tolerance, ipopt_max_iterations : IPOPT settings.
    budget_clock : ``"wall"`` (default: a real-time node) or ``"cpu"``: the
        clock the time budget is judged on. The offline simulator uses the
        solving thread's CPU time so that a run's results do not depend on
        what else the machine is doing (a preempted solve is not an overrun).
    tilt_entry_s : a cold start outside the nominal tilt band gets a band
        shifted to hold it on its edge, sliding linearly back to the nominal band
        within this time [s] (0 = the nominal band at once; decision D3b of docs/nmpc.md).
    tilt_entry_edges : ``"both"`` (default): the entry band's edges move together
        (the nominal band shifted); ``"near"``: only the edge next to the start
        moves (the band widened), the far one stays where it is (D3b says why not).
    """

    horizon_steps: int = 7
    sample_s: float = 0.1
    solver: str = "sqp_hpipm"
    codegen: bool = True
    sqp_iterations: int = 1
    first_solve_iterations: int = 20
    step_tolerance: float = 1e-6
    qp_tolerance: float = 1e-4
    regularization: float = 1e-6
    input_damping: float = 1e-2
    refinement_damping: float | None = None
    refinement_qp_tolerance: float | None = None
    time_budget_s: float | None = None
    obstacle_slots: int = 1
    ipopt_tolerance: float = 1e-6
    ipopt_max_iterations: int = 200
    tilt_entry_s: float = 0.0
    tilt_entry_edges: str = "both"
    budget_clock: str = "wall"

    def __post_init__(self) -> None:
        if not (isinstance(self.horizon_steps, int) and 1 <= self.horizon_steps <= 100):
            raise ValueError(f"horizon_steps must be an int in [1, 100], got {self.horizon_steps}")
        _positive("sample_s", self.sample_s)
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {self.solver!r}")
        for name in ("sqp_iterations", "first_solve_iterations", "ipopt_max_iterations"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"{name} must be an int >= 1, got {v}")
        if not float(self.input_damping) >= 0.0:
            raise ValueError(f"input_damping must be >= 0, got {self.input_damping}")
        if self.refinement_damping is not None and not float(self.refinement_damping) >= 0.0:
            raise ValueError(f"refinement_damping must be >= 0 or None, got {self.refinement_damping}")
        if self.refinement_qp_tolerance is not None:
            _positive("refinement_qp_tolerance", self.refinement_qp_tolerance)
        for name in ("step_tolerance", "qp_tolerance", "regularization", "ipopt_tolerance"):
            _positive(name, getattr(self, name))
        if self.time_budget_s is not None and not float(self.time_budget_s) > 0.0:
            raise ValueError(f"time_budget_s must be > 0 or None, got {self.time_budget_s}")
        if self.budget_clock not in BUDGET_CLOCKS:
            raise ValueError(f"budget_clock must be one of {BUDGET_CLOCKS}, got {self.budget_clock!r}")
        if not (math.isfinite(float(self.tilt_entry_s)) and 0.0 <= float(self.tilt_entry_s) <= 10.0):
            raise ValueError(f"tilt_entry_s must be in [0, 10] s, got {self.tilt_entry_s}")
        if self.tilt_entry_edges not in TILT_ENTRY_EDGES:
            raise ValueError(f"tilt_entry_edges must be one of {TILT_ENTRY_EDGES}, got {self.tilt_entry_edges!r}")
        if not (isinstance(self.obstacle_slots, int) and 0 <= self.obstacle_slots <= 16):
            raise ValueError(f"obstacle_slots must be an int in [0, 16], got {self.obstacle_slots}")

    @property
    def budget_s(self) -> float:
        """Effective time budget per solve [s]."""
        return float(self.sample_s if self.time_budget_s is None else self.time_budget_s)


@dataclass(frozen=True)
class MpcSolution:
    """Result of one NMPC sample.

    Attributes
    ----------
    t_s : sample time t_k [s].
    status : solver status text, or the reason for the fallback.
    success : the solver's own answer was accepted (no fallback).
    iterations : SQP (QP) or IPOPT iterations.
    solve_time_s : wall time of the numerical solve [s] (the only
        wall-clock quantity; it never changes the result unless the time
        budget is exceeded).
    states : (N+1, 18) predicted nominal states (layout ``nmpc_model``).
    inputs : (N, 6) predicted nominal wrenches (F̄0 [N], τ̄0 [N·m]; {F_c}).
    slacks : (N, n_s) soft-constraint slacks (zero while all hold).
    fallback : one of ``FALLBACKS``.
    terminal_constraint_active : Ω_r × Ω_t was imposed on x̄_N.
    cost : objective at the solution's linearisation point.
    """

    t_s: float
    status: str
    success: bool
    iterations: int
    solve_time_s: float
    states: np.ndarray
    inputs: np.ndarray
    slacks: np.ndarray
    fallback: str
    terminal_constraint_active: bool
    cost: float = float("nan")
    extra: dict = field(default_factory=dict)

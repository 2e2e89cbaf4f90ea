"""Transcription of the NMPC (42) into a stage-structured nonlinear program.

Multiple shooting with RK4 (``nmpc_model``). Decision vector, ordered stage
by stage as the structure-exploiting QP solver (HPIPM) wants it::

    w = [x_0, u_0, x_1, u_1, ..., x_{N-1}, u_{N-1}, x_N]
    u_k = [F̄0 (3) N, τ̄0 (3) N·m, s_tilt, s_rate, s_obs (n_obs), s_Ωr, s_Ωt]

Constraints, ordered ``[gap_0, path_0, gap_1, path_1, ...]``:

* ``gap_k = F(x_k, u_k) − x_{k+1} = 0`` (dynamics (21), RK4),
* ``path_k``: the tightened input set (44) on u_k as inscribed polytopes
  (16-gon in the F̄h disc, 26-face polytope in the τ̄m ball; the F̄z interval
  is a simple bound), and the state constraints (43) on ``x⁺ = F(x_k, u_k)``
  (i.e. on x_{k+1}, written as a function of stage k so that a slack in u_k
  can soften it): tilt band, ‖ω̄‖ ≤ ω̄max (26-face polytope), every inflated
  obstacle, and at the last stage the terminal set Ω_r × Ω_t (Props. 3, 4).

Every numeric quantity that a user may change at run time (goal pose,
obstacles, bounds, weights, terminal levels) is a *parameter* ``p`` so that a
new goal never rebuilds or recompiles the solver. The cost is a sum of squares
``½‖r(w, p)‖²`` plus the linear exact-penalty term ``cᵀw`` on the slacks,
which is what the Gauss-Newton SQP in ``nmpc_solver`` exploits.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from mavts_controller.mpc import model as nm

WEIGHT_NAMES = ("q11", "q12", "r1", "q21", "q22", "r2", "h11", "h21", "h22", "k6", "k8",
                "slack_quadratic", "slack_linear")
"""Order of the weight parameters in the parameter vector (see MpcWeights)."""
BOUND_NAMES = ("tilt_lo", "tilt_hi", "omega_max_rad_s", "F_h_center_x_N", "F_h_center_y_N",
               "F_h_radius_N", "tau_max_Nm", "eps_r", "eps_t_sq")
"""Order of the bound parameters (the F̄z interval enters as variable bounds)."""
N_FIXED_SLACKS = 4
"""tilt, rate, Ω_r, Ω_t slacks per stage (plus one per obstacle)."""
DISC_SIDES = 16
"""Sides of the regular polygon inscribed in the F̄h disc of S̄5."""
DISC_NORMALS = np.array([[np.cos(a), np.sin(a)]
                         for a in 2.0 * np.pi * np.arange(DISC_SIDES) / DISC_SIDES])
DISC_OFFSET = float(np.cos(np.pi / DISC_SIDES))
"""Face distance of the inscribed polygon per unit disc radius (0.981)."""
BALL_NORMALS = np.array([d for d in itertools.product((-1.0, 0.0, 1.0), repeat=3) if any(d)])
BALL_NORMALS = BALL_NORMALS / np.linalg.norm(BALL_NORMALS, axis=1)[:, None]
BALL_VERTEX_RADIUS = 1.1280928107595818
"""Distance of every vertex of {τ : nᵢᵀτ ≤ 1} for the 26 normals above (all 48
vertices are equidistant; checked with scipy's HalfspaceIntersection in
test_nmpc.py)."""
BALL_OFFSET = 1.0 / BALL_VERTEX_RADIUS
"""Face distance per unit ball radius so the polytope lies inside S̄7 (0.886)."""


@dataclass(frozen=True)
class ProblemLayout:
    """Index bookkeeping of the transcription (sizes and offsets into w)."""

    horizon_steps: int
    n_obstacles: int

    @property
    def nu(self) -> int:
        """Stage input size: wrench (6) + slacks."""
        return nm.INPUT_DIM + N_FIXED_SLACKS + self.n_obstacles

    @property
    def stage_size(self) -> int:
        """Size of one (x_k, u_k) block."""
        return nm.STATE_DIM + self.nu

    @property
    def n_w(self) -> int:
        """Length of the decision vector."""
        return self.horizon_steps * self.stage_size + nm.STATE_DIM

    @property
    def n_p(self) -> int:
        """Length of the parameter vector."""
        return 3 + 9 + 4 * self.n_obstacles + len(BOUND_NAMES) + len(WEIGHT_NAMES)

    def x_index(self, k: int) -> slice:
        """Slice of x_k in w."""
        start = k * self.stage_size
        return slice(start, start + nm.STATE_DIM)

    def u_index(self, k: int) -> slice:
        """Slice of u_k in w."""
        start = k * self.stage_size + nm.STATE_DIM
        return slice(start, start + self.nu)

    # offsets of the slacks inside u_k
    @property
    def s_tilt(self) -> int:
        return nm.INPUT_DIM

    @property
    def s_rate(self) -> int:
        return nm.INPUT_DIM + 1

    def s_obs(self, j: int) -> int:
        return nm.INPUT_DIM + 2 + j

    @property
    def s_term_r(self) -> int:
        return nm.INPUT_DIM + 2 + self.n_obstacles

    @property
    def s_term_t(self) -> int:
        return nm.INPUT_DIM + 3 + self.n_obstacles


@dataclass(frozen=True)
class SymbolicProblem:
    """The NLP as CasADi SX expressions of (w, p)."""

    layout: ProblemLayout
    w: ca.SX
    p: ca.SX
    residual: ca.SX
    linear_cost: ca.SX
    constraints: ca.SX
    constraint_lb: np.ndarray
    constraint_ub: np.ndarray


def split_parameters(p: ca.SX, layout: ProblemLayout) -> dict[str, ca.SX]:
    """Name the entries of the parameter vector (symbolic)."""
    out: dict[str, ca.SX] = {"p_d": p[0:3], "R_d": ca.reshape(p[3:12], 3, 3).T}
    i = 12
    out["obstacles"] = [(p[i + 4 * j: i + 4 * j + 3], p[i + 4 * j + 3])
                        for j in range(layout.n_obstacles)]
    i += 4 * layout.n_obstacles
    for name in BOUND_NAMES + WEIGHT_NAMES:
        out[name] = p[i]
        i += 1
    return out


def terminal_values(x: ca.SX, prm: dict[str, ca.SX]) -> tuple[ca.SX, ca.SX]:
    """(V_r, V_t) of Props. 3-4 at state x.

    Notes
    -----
    ``V_r = ½tr(I − R_dᵀR) + ½h11‖ω + k6 e_R‖²`` and
    ``V_t = ½(h21‖p_e‖² + h22‖v + k8 p_e‖²) = ½ζ_tᵀH_tζ_t`` with
    ``H_t = A_tᵀ diag(h21, h22) A_t`` (53).
    """
    R = nm.rotation_of(x)
    e_R = nm.attitude_error_sx(R, prm["R_d"])
    w_e = x[nm.OMEGA] + prm["k6"] * e_R
    p_e = x[nm.POS] - prm["p_d"]
    v_e = x[nm.VEL] + prm["k8"] * p_e
    V_r = 0.5 * (3.0 - ca.trace(prm["R_d"].T @ R)) + 0.5 * prm["h11"] * ca.sumsqr(w_e)
    V_t = 0.5 * (prm["h21"] * ca.sumsqr(p_e) + prm["h22"] * ca.sumsqr(v_e))
    return V_r, V_t


def build_problem(layout: ProblemLayout, m_t_kg: float, M_t_kg_m2: np.ndarray,
                  gravity_m_s2: float, sample_s: float) -> SymbolicProblem:
    """Transcribe (42) into residual, linear cost and constraints.

    Notes
    -----
    Stage cost (integrated with the rectangle rule, weight ``dt``):
    ``N_r = q11‖e_R‖² + q12‖ω + k6 e_R‖² + r1‖τ‖²`` (Prop. 3) and
    ``N_t = q21‖p_e‖² + q22‖v + k8 p_e‖² + r2‖F + m_t Rᵀ g e3‖²`` (Prop. 4);
    terminal cost ``V_r + V_t`` with ``½tr(I − R_dᵀR) = ¼‖R − R_d‖_F²``.
    Slacks cost ``slack_linear·s + ½ slack_quadratic·s²`` (exact penalty).
    """
    N = layout.horizon_steps
    F_step = nm.discrete_function(m_t_kg, M_t_kg_m2, gravity_m_s2, sample_s)
    w = ca.SX.sym("w", layout.n_w)
    p = ca.SX.sym("p", layout.n_p)
    prm = split_parameters(p, layout)
    e3 = ca.DM([0.0, 0.0, 1.0])
    sq = ca.sqrt
    residuals, linear, cons, lb, ub = [], [], [], [], []
    for k in range(N):
        x = w[layout.x_index(k)]
        u = w[layout.u_index(k)]
        x_next = w[layout.x_index(k + 1)]
        R = nm.rotation_of(x)
        e_R = nm.attitude_error_sx(R, prm["R_d"])
        p_e = x[nm.POS] - prm["p_d"]
        F, tau = u[nm.FORCE], u[nm.TORQUE]
        slacks = u[nm.INPUT_DIM:]
        scale = sq(2.0 * sample_s)
        residuals += [
            scale * sq(prm["q11"]) * e_R,
            scale * sq(prm["q12"]) * (x[nm.OMEGA] + prm["k6"] * e_R),
            scale * sq(prm["r1"]) * tau,
            scale * sq(prm["q21"]) * p_e,
            scale * sq(prm["q22"]) * (x[nm.VEL] + prm["k8"] * p_e),
            scale * sq(prm["r2"]) * (F + m_t_kg * gravity_m_s2 * (R.T @ e3)),
            sq(prm["slack_quadratic"]) * slacks,
        ]
        linear.append(ca.vertcat(ca.SX.zeros(nm.STATE_DIM + nm.INPUT_DIM),
                                 prm["slack_linear"] * ca.SX.ones(slacks.numel())))
        # dynamics gap
        x_plus = F_step(x, u[0:nm.INPUT_DIM])
        cons.append(x_plus - x_next)
        lb.append(np.zeros(nm.STATE_DIM))
        ub.append(np.zeros(nm.STATE_DIM))
        # tightened input set (44) as inscribed polytopes: linear, so every SQP
        # iterate is inside Ū (a linearised ‖τ‖² ≤ τ̄² is void at τ = 0)
        c_h = ca.vertcat(prm["F_h_center_x_N"], prm["F_h_center_y_N"])
        cons.append(ca.DM(DISC_NORMALS) @ (F[0:2] - c_h) - DISC_OFFSET * prm["F_h_radius_N"])
        cons.append(ca.DM(BALL_NORMALS) @ tau - BALL_OFFSET * prm["tau_max_Nm"])
        n_lin = DISC_NORMALS.shape[0] + BALL_NORMALS.shape[0]
        lb.append(np.full(n_lin, -np.inf))
        ub.append(np.zeros(n_lin))
        # state constraints on x_{k+1}, softened by the stage-k slacks
        R_plus = nm.rotation_of(x_plus)
        tilt = R_plus[2, 2]
        s = layout
        cons.append(tilt + u[s.s_tilt] - prm["tilt_lo"])
        cons.append(tilt - u[s.s_tilt] - prm["tilt_hi"])
        lb += [[0.0], [-np.inf]]
        ub += [[np.inf], [0.0]]
        # ‖ω̄‖ ≤ ω̄max as the same inscribed 26-face polytope as S̄7: a linearised
        # ‖ω‖² ≤ ω̄² under-estimates a convex function and let the real-time
        # iteration overshoot the rate bound by 20 % (measured)
        n_rate = BALL_NORMALS.shape[0]
        cons.append(ca.DM(BALL_NORMALS) @ x_plus[nm.OMEGA]
                    - BALL_OFFSET * prm["omega_max_rad_s"] - u[s.s_rate])
        lb.append(np.full(n_rate, -np.inf))
        ub.append(np.zeros(n_rate))
        for j, (centre, radius) in enumerate(prm["obstacles"]):
            clearance = (ca.sumsqr(x_plus[nm.POS] - centre) - radius ** 2) / (2.0 * radius)
            cons.append(clearance + u[s.s_obs(j)])
            lb.append([0.0])
            ub.append([np.inf])
        if k == N - 1:
            V_r, V_t = terminal_values(x_plus, prm)
            cons.append(V_r - prm["eps_r"] - u[s.s_term_r])
            cons.append(V_t - prm["eps_t_sq"] - u[s.s_term_t])
            lb += [[-np.inf], [-np.inf]]
            ub += [[0.0], [0.0]]
    x_N = w[layout.x_index(N)]
    R_N = nm.rotation_of(x_N)
    e_RN = nm.attitude_error_sx(R_N, prm["R_d"])
    p_eN = x_N[nm.POS] - prm["p_d"]
    residuals += [
        sq(0.5) * (ca.reshape(R_N.T, 9, 1) - ca.reshape(prm["R_d"].T, 9, 1)),
        sq(prm["h11"]) * (x_N[nm.OMEGA] + prm["k6"] * e_RN),
        sq(prm["h21"]) * p_eN,
        sq(prm["h22"]) * (x_N[nm.VEL] + prm["k8"] * p_eN),
    ]
    linear.append(ca.SX.zeros(nm.STATE_DIM))
    return SymbolicProblem(
        layout=layout, w=w, p=p,
        residual=ca.vertcat(*residuals),
        linear_cost=ca.vertcat(*linear),
        constraints=ca.vertcat(*cons),
        constraint_lb=np.concatenate([np.ravel(a) for a in lb]).astype(float),
        constraint_ub=np.concatenate([np.ravel(a) for a in ub]).astype(float),
    )

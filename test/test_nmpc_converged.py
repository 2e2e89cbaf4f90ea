"""The converged SQP of the nominal NMPC (docs/nmpc.md D6, D8): agreement with IPOPT, its stated tolerance, and
the fall back to fewer iterations when the time budget is small."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from mavts_controller.airframe import build_system_model, load_airframe
from mavts_controller.mpc import model as nm
from mavts_controller.mpc import problem as npb
from mavts_controller.mpc.configure import CONVERGED_OPTIONS
from mavts_controller.mpc.nominal_mpc import NominalMpc, state_vector
from mavts_controller.mpc.types import Obstacle
from mavts_controller.state import LoadReference

_SYSTEM = build_system_model(load_airframe("paper_6quad"))
M_T = _SYSTEM.m_t_kg
M_INERTIA = np.array(_SYSTEM.M_t_kg_m2)
G = _SYSTEM.gravity_m_s2
CONVERGED = dict(CONVERGED_OPTIONS, time_budget_s=math.inf)
"""The converged SQP (docs/nmpc.md D6): undamped, accurate QPs after the first iteration."""


def paper_mpc(**config: object) -> tuple[NominalMpc, object]:
    """The paper_6quad controller's NMPC (its weights and sets: the undamped SQP cycles with this module's
    much smaller input weights) and the paper scenario of seed 1."""
    from mavts_controller.algorithm import TubeMpcController
    from mavts_controller.mpc.configure import mpc_config
    from mavts_controller.nominal_sim import paper_scenario
    airframe = load_airframe("paper_6quad")
    scenario = paper_scenario(1)
    ctrl = TubeMpcController(airframe, [Obstacle(scenario.obstacle_centre_m, scenario.obstacle_radius_m)],
                             mpc_config(airframe, **config))
    return ctrl.mpc, scenario


class CountingClock:
    """A clock that advances 1 s per reading: iteration times are then exact."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        self.now += 1.0
        return self.now


def warm_problem(m: NominalMpc, scenario: object) -> tuple:
    """The back end's arguments at the second sample (a warm start) of the paper scenario."""
    m.reset()
    x = state_vector(scenario.initial)
    goal = LoadReference(scenario.goal_position_m, scenario.goal_rotation)
    first = m.solve(x, goal, 0.0)
    seen = []
    solve = m.backend.solve

    def recording(*args):
        seen.append(args)
        return solve(*args)

    m.backend.solve = recording
    try:
        m.solve(nm.rk4_numpy(x, first.inputs[0], 0.1, M_T, M_INERTIA, G), goal, 0.1)
    finally:
        del m.backend.solve
    return seen[0][:4]


def test_converged_sqp_agrees_with_ipopt_on_the_same_problem() -> None:
    """Stated tolerance: the SQP stops at ‖Δw‖∞ ≤ 1e-3; its cost is then within 1e-4 (relative) and its
    first wrench within 0.2 N, N·m of IPOPT's (tolerance 1e-6) on the same warm-started problem."""
    m, scenario = paper_mpc(**CONVERGED)
    w0, p, lbw, ubw = warm_problem(m, scenario)
    ipopt, _ = paper_mpc(solver="ipopt", time_budget_s=math.inf)
    a = ipopt.backend.solve(w0, p, lbw, ubw, 1)
    b = m.backend.solve(w0, p, lbw, ubw, 40)
    assert a.success and a.converged and b.success and b.converged, (a.status, b.status)
    assert b.status == "converged" and b.step_norm <= 1e-3 and 1 < b.iterations < 40
    u = m.layout.u_index(0)
    final = ipopt.backend.solve(b.w, p, lbw, ubw, 1)  # IPOPT's cost of the SQP's answer: from it, IPOPT
    assert final.cost == pytest.approx(a.cost, rel=1e-4)  # finds its own optimum again
    np.testing.assert_allclose(b.w[u][:6], a.w[u][:6], atol=0.2)
    rti = paper_mpc(time_budget_s=math.inf)[0].backend.solve(w0, p, lbw, ubw, 1)
    assert rti.iterations == 1 and not rti.converged and rti.status == "max_iterations"
    assert np.abs(rti.w[u][:6] - a.w[u][:6]).max() > 0.2  # one damped iteration is not converged


def test_converged_solutions_report_their_step_and_tolerance() -> None:
    m, scenario = paper_mpc(**CONVERGED)
    x = state_vector(scenario.initial)
    goal = LoadReference(scenario.goal_position_m, scenario.goal_rotation)
    first = m.solve(x, goal, 0.0)
    second = m.solve(nm.rk4_numpy(x, first.inputs[0], 0.1, M_T, M_INERTIA, G), goal, 0.1)
    assert second.success and second.status == "converged" and second.extra["converged"]
    assert second.extra["step_norm"] <= second.extra["step_tolerance"] == 1e-3
    assert 1 < second.iterations < 40


@pytest.mark.parametrize("budget_s, iterations", [(2.5, 1), (5.5, 2), (7.5, 3)])
def test_a_small_budget_stops_the_sqp_after_fewer_iterations(budget_s: float, iterations: int) -> None:
    """Each iteration takes 1 s on the counting clock; an iteration starts only when it ends within the budget."""
    from mavts_controller.mpc.solver import GaussNewtonSqp
    m, scenario = paper_mpc(**CONVERGED)
    w0, p, lbw, ubw = warm_problem(m, scenario)
    c = m.config
    problem = npb.build_problem(m.layout, m.model.m_t_kg, m.model.M_t_kg_m2, m.model.gravity_m_s2, c.sample_s)
    timed = GaussNewtonSqp(problem, c.codegen, c.regularization, c.step_tolerance, c.qp_tolerance,
                           c.input_damping, c.refinement_damping, c.refinement_qp_tolerance, CountingClock())
    result = timed.solve(w0, p, lbw, ubw, 40, budget_s)
    assert result.success and result.status == "iteration_budget" and not result.converged
    assert result.iterations == iterations
    # the NMPC adopts such a plan and says so: the solver's status, success, no fallback
    m.backend = timed
    m.config = replace(c, time_budget_s=budget_s)
    x = state_vector(scenario.initial)
    goal = LoadReference(scenario.goal_position_m, scenario.goal_rotation)
    m.reset()
    first = m.solve(x, goal, 0.0)  # cold start: exempt from the budget
    assert first.iterations > iterations
    sol = m.solve(nm.rk4_numpy(x, first.inputs[0], 0.1, M_T, M_INERTIA, G), goal, 0.1)
    assert sol.success and sol.fallback == "none" and sol.status == "iteration_budget"
    assert sol.iterations == iterations and not sol.extra["converged"]

"""Closed-loop tests of Algorithm 1 (TubeMpcController) on the nominal load model.

Seeds: scenario seeds draw the paper's initial offsets and yaw
(``nominal_sim.paper_scenario``), disturbance seeds the U(−1, 1) accelerations
(``NominalSimSettings.seed``); both are in the test ids.
"""

from __future__ import annotations

import math
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from mavts_bringup.faults.sim_harness import FaultySolver
from mavts_controller.algorithm import TubeMpcController
from mavts_controller.mpc.configure import mpc_config
from mavts_controller.mpc.solver import BackendResult
from mavts_controller.mpc.types import Obstacle
from mavts_controller.nominal_sim import NominalSimSettings, paper_scenario, run_closed_loop
from mavts_controller.so3 import exp_so3
from mavts_controller.state import LoadReference, LoadState, VehicleState

GOAL_POSITION_TOL_M = 0.15  # c1 of Problem 1
GOAL_ANGLE_TOL_RAD = 0.1  # c2 of Problem 1
RUN_S = 12.0  # the nominal reaches the goal in about 7 s


@pytest.fixture(scope="module")
def controller(paper_airframe) -> TubeMpcController:
    # budget = inf: a loaded CI machine must not turn the test into a timing test
    scenario = paper_scenario(1)
    return TubeMpcController(paper_airframe, [Obstacle(scenario.obstacle_centre_m,
                                                 scenario.obstacle_radius_m)],
                             mpc_config(paper_airframe, time_budget_s=math.inf))


def use_scenario(controller: TubeMpcController, seed: int):
    scenario = paper_scenario(seed)
    controller.set_obstacles([Obstacle(scenario.obstacle_centre_m, scenario.obstacle_radius_m)])
    controller.reset()
    return scenario


def vehicles(n: int) -> list[VehicleState]:
    return [VehicleState(np.eye(3), np.zeros(3), 0.0) for _ in range(n)]


@pytest.mark.slow  # 12 s of the paper's scenario closed around the NMPC, per seed pair
@pytest.mark.parametrize("scenario_seed, disturbance_seed", [(1, 11), (2, 22)])
def test_paper_scenario_reaches_goal_within_constraints_and_tube(
        controller: TubeMpcController, scenario_seed: int, disturbance_seed: int) -> None:
    scenario = use_scenario(controller, scenario_seed)
    log = run_closed_loop(controller, scenario, RUN_S, NominalSimSettings(seed=disturbance_seed))
    lim = controller.airframe.limits
    tube = controller.tube
    assert log.final_position_error_m <= GOAL_POSITION_TOL_M
    assert log.final_angle_rad <= GOAL_ANGLE_TOL_RAD
    assert np.all(log.clearance_m > 0.0), log.clearance_m.min()  # COM outside the sphere
    assert lim.tilt_cos_min <= log.tilt_cos.min() and log.tilt_cos.max() <= lim.tilt_cos_max
    assert log.rate_rad_s.max() <= lim.omega_max_rad_s
    assert np.all(log.inside_tube)
    assert log.attitude_error.max() <= tube.attitude_error
    assert log.position_error_m.max() <= tube.position_m
    assert set(log.fallback) == {"none"}
    # the load actually went around the obstacle: it started more than 5 m away
    assert np.linalg.norm(scenario.initial.position_m) > 10.0


def test_initialisation_and_sampling(controller: TubeMpcController) -> None:
    scenario = use_scenario(controller, 3)
    ref = LoadReference(scenario.goal_position_m, scenario.goal_rotation)
    state = scenario.initial
    out = controller.step(state, vehicles(6), ref, 0.0)
    # ζ̄(0) = ζ(0): no tracking error, feedback = nominal wrench
    np.testing.assert_allclose(out.nominal.position_m, state.position_m)
    np.testing.assert_allclose(out.nominal.rotation, state.rotation, atol=1e-12)
    np.testing.assert_allclose(out.diagnostics.force_N, out.nominal.force_N, atol=1e-9)
    plan_times = {controller.plan.t_s}
    prev_plan = controller.plan
    for k in range(1, 51):  # half a second: five more plans, each at its sample time
        t = 0.01 * k
        x_before = controller._nominal_state(prev_plan, t)[0]
        out = controller.step(state, vehicles(6), ref, t)
        plan = controller.plan
        if plan is not prev_plan:
            # the new plan starts where the old nominal trajectory is now (step 8)
            np.testing.assert_allclose(plan.states[0][:3], x_before[:3], atol=1e-12)
            prev_plan = plan
        plan_times.add(plan.t_s)
        assert out.diagnostics.mpc_t_s == plan.t_s
    assert len(plan_times) == 6  # t = 0, 0.1, ..., 0.5: at the sample times only
    np.testing.assert_allclose(np.diff(sorted(plan_times)), 0.1, atol=1e-9)
    assert len(out.commands) == 6 and all(c.thrust_N > 0 for c in out.commands)


def test_feedback_is_not_blocked_by_a_slow_solve(controller: TubeMpcController) -> None:
    scenario = use_scenario(controller, 4)
    ref = LoadReference(scenario.goal_position_m, scenario.goal_rotation)
    state = scenario.initial
    controller.solve_mpc(state, ref, 0.0)
    first_plan = controller.plan
    release = threading.Event()
    entered = threading.Event()

    backend = controller.mpc.backend

    class Slow:  # the back end, held up until released
        def solve(self, *args: object) -> BackendResult:
            entered.set()
            release.wait(timeout=10.0)
            return backend.solve(*args)

    controller.mpc.backend = Slow()
    worker = threading.Thread(target=controller.solve_mpc, args=(state, ref, 0.1))
    worker.start()
    try:
        assert entered.wait(timeout=10.0)
        for k in range(5):  # the feedback keeps running on the old plan
            out = controller.feedback(state, vehicles(6), 0.1 + 0.01 * k)
            assert out.diagnostics.mpc_t_s == 0.0
        assert controller.plan is first_plan
    finally:
        release.set()
        worker.join(timeout=10.0)
        controller.mpc.backend = backend
    assert controller.plan.t_s == pytest.approx(0.1)
    out = controller.feedback(state, vehicles(6), 0.15)
    assert out.diagnostics.mpc_t_s == pytest.approx(0.1)


def test_injected_failure_is_reported_and_commands_continue(controller: TubeMpcController) -> None:
    scenario = use_scenario(controller, 5)
    ref = LoadReference(scenario.goal_position_m, scenario.goal_rotation)
    state = scenario.initial
    controller.step(state, vehicles(6), ref, 0.0)
    backend = controller.mpc.backend
    controller.mpc.backend = FaultySolver(backend, overrun_cpu_s=0.0)
    controller.mpc.backend.fault = "failure"
    try:
        out = controller.step(state, vehicles(6), ref, 0.1)
    finally:
        controller.mpc.backend = backend
    d = out.diagnostics
    assert d.fallback == "shifted_previous" and not d.mpc_success and d.mpc_status == "injected_failure"
    assert len(out.commands) == 6 and d.allocation_feasible


@pytest.mark.slow  # 7 s closed around the NMPC
def test_goal_change_at_run_time(controller: TubeMpcController) -> None:
    scenario = use_scenario(controller, 6)
    goal = scenario.goal_rotation
    backend = controller.mpc.backend
    start = LoadState(np.zeros(3), goal, np.zeros(3), np.zeros(3))
    moved = replace(scenario, initial=start, goal_position_m=np.array([1.0, -0.5, -0.5]),
                    goal_rotation=exp_so3([0.0, 0.0, 0.4]) @ goal)
    log = run_closed_loop(controller, moved, 7.0, NominalSimSettings(seed=66))
    assert controller.mpc.backend is backend
    assert log.final_position_error_m <= GOAL_POSITION_TOL_M
    assert log.final_angle_rad <= GOAL_ANGLE_TOL_RAD


def test_inadmissible_initial_and_goal_raise(controller: TubeMpcController) -> None:
    scenario = use_scenario(controller, 7)
    ref = LoadReference(scenario.goal_position_m, scenario.goal_rotation)
    upright = LoadState(scenario.initial.position_m, np.eye(3), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match=r"load_state\.rotation.*0\.8"):
        controller.step(upright, vehicles(6), ref, 0.0)
    controller.reset()
    spinning = LoadState(scenario.initial.position_m, scenario.initial.rotation, np.zeros(3),
                         np.array([0.0, 0.0, 1.5]))
    with pytest.raises(ValueError, match=r"angular_velocity_rad_s.*bound"):
        controller.step(spinning, vehicles(6), ref, 0.0)
    controller.reset()
    bad_goal = LoadReference(scenario.obstacle_centre_m, scenario.goal_rotation)
    with pytest.raises(ValueError, match=r"reference\.position_m.*obstacle"):
        controller.step(scenario.initial, vehicles(6), bad_goal, 0.0)
    controller.reset()
    with pytest.raises(RuntimeError, match="before the first solve"):
        controller.feedback(scenario.initial, vehicles(6), 0.0)


def test_bench_cli_writes_the_figures(tmp_path: Path) -> None:
    import json

    from mavts_controller.tools import bench_mpc
    out = tmp_path / "bench.json"
    assert bench_mpc.main(["--steps", "5", "--skip-n20", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    figures = doc["figures"]
    assert set(figures) == {"mpc_solve_median_ms", "mpc_solve_p99_ms", "mpc_solve_max_ms",
                            "feedback_allocation_median_ms", "mpc_sqp_iteration_median_ms",
                            "mpc_converged_solve_median_ms", "mpc_converged_solve_p99_ms",
                            "mpc_converged_iterations_median", "mpc_ipopt_solve_median_ms"}
    for name, fig in figures.items():
        assert fig["value"] > 0.0 and fig["unit"] == ("-" if name.endswith("iterations_median") else "ms")
        assert fig["target"]
    # the converged closed loop takes more than one SQP iteration per sample, each shorter than the solve
    assert figures["mpc_converged_iterations_median"]["value"] > 1
    assert figures["mpc_sqp_iteration_median_ms"]["value"] < figures["mpc_converged_solve_median_ms"]["value"]
    assert 0.0 < doc["extra"]["converged_fraction"] <= 1.0
    assert doc["seed"] == 1
    with pytest.raises(SystemExit) as err:
        bench_mpc.main(["--steps", "1"])
    assert err.value.code == 2


def test_mpc_section_keys_are_checked(paper_airframe) -> None:
    from mavts_controller.airframe import MpcSettings
    from mavts_controller.mpc.configure import mpc_weights
    bad_opts = replace(paper_airframe, mpc=MpcSettings(0.7, 0.1, {}, {"tilt_margn": 0.01}))
    with pytest.raises(ValueError, match="tilt_margn"):
        mpc_config(bad_opts)
    bad_weights = replace(paper_airframe, mpc=MpcSettings(0.7, 0.1, {"position": 1.0}, {}))
    with pytest.raises(ValueError, match="position"):
        mpc_weights(bad_weights)
    cfg = mpc_config(paper_airframe)
    assert cfg.horizon_steps == 7 and cfg.sample_s == 0.1 and cfg.solver == "sqp_hpipm"


def test_feedback_past_the_horizon_follows_the_terminal_law(controller) -> None:
    scenario = use_scenario(controller, 8)
    ref = LoadReference(scenario.goal_position_m, scenario.goal_rotation)
    near = LoadState(np.array([0.3, -0.2, 0.2]), scenario.goal_rotation, np.zeros(3),
                     np.zeros(3))
    controller.solve_mpc(near, ref, 0.0)
    distances = []
    for t in (0.7, 2.0, 6.0):  # the plan ends at 0.7 s; no new solve (MPC "stalled")
        out = controller.feedback(near, vehicles(6), t)
        assert np.all(np.isfinite(out.nominal.position_m)) and len(out.commands) == 6
        distances.append(np.linalg.norm(out.nominal.position_m - ref.position_m))
    assert distances[2] < distances[1] < distances[0]

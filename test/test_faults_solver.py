"""Solver rows of the fault table: injected failures, NaN, overruns and a killed NMPC worker."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mavts_bringup.faults import sim_faults, sim_worker
from mavts_bringup.faults.model import FaultContext
from mavts_bringup.faults.sim_harness import FaultySolver
from mavts_controller.mpc.worker import MpcWorker


@pytest.mark.parametrize("run, status", [(sim_faults.run_solver_failure, "injected_failure"),
                                         (sim_faults.run_solver_nan, "non_finite_solution"),
                                         (sim_faults.run_solver_overrun, "overrun")])
def test_solver_faults_fall_back_and_recover(run, status: str, tmp_path: Path) -> None:
    result = run(FaultContext(out_dir=tmp_path, seed=1))
    assert result.injected and result.detected, result.detail
    assert result.detection_time_s <= sim_faults.DETECTION_BOUND_S
    assert f"10/10 solves reported {status}" in result.detail
    assert "fallbacks 6 shifted then 4 terminal" in result.detail and "finite and in bounds" in result.detail
    assert result.behaviour_held and result.recovered, result.detail
    assert result.margins["nominal_input_N"] >= -1e-6  # the fallback plan's wrench stays in the tightened set


def test_a_nan_solution_is_named_and_never_adopted() -> None:
    """Directly on the NMPC: a back end that claims success with NaN gives a finite fallback plan."""
    from mavts_controller.controller_setup import ControllerSpec, build_tube_mpc
    from mavts_controller.state import LoadReference, LoadState

    controller = build_tube_mpc(ControllerSpec(tilt_cos_band=(0.95, 1.0)))
    state = LoadState(np.array([0.0, 0.0, -2.0]), np.eye(3), np.zeros(3), np.zeros(3))
    reference = LoadReference(np.array([0.5, 0.0, -2.0]), np.eye(3))
    controller.solve_mpc(state, reference, 0.0)
    mpc = controller.mpc
    mpc.backend = FaultySolver(mpc.backend, overrun_cpu_s=0.0)
    mpc.backend.fault = "nan"
    solution = controller.solve_mpc(state, reference, 0.1)
    assert solution.status == "non_finite_solution" and solution.fallback == "shifted_previous"
    assert np.isfinite(solution.inputs).all() and np.isfinite(controller.plan.states).all()


@pytest.mark.slow  # spawns and kills a solver process and times its restart
def test_a_killed_worker_is_restarted(tmp_path: Path) -> None:
    result = sim_worker.run_worker_killed(FaultContext(out_dir=tmp_path, seed=0))
    assert result.injected and result.detected, result.detail
    assert result.detection_time_s <= sim_worker.DETECTION_BOUND_S
    assert result.behaviour_held and result.recovered, result.detail


def test_worker_restarts_are_bounded() -> None:
    worker = MpcWorker(sim_worker.SPEC, max_restarts=0)
    worker.start(sim_worker.START_TIMEOUT_S)
    pid = worker.pid
    try:
        import os
        import signal
        os.kill(pid, signal.SIGKILL)
        worker._process.join(5.0)  # noqa: SLF001 - wait for the reaper, as the owner's next tick would
        assert not worker.alive
        assert worker.restart() is False and worker.restarts == 0
        assert worker.submit(object()) is False  # nothing to solve on: refused, not an overrun
        assert worker.overruns == 0
    finally:
        worker.stop()


@pytest.mark.ros
@pytest.mark.slow  # a controller node run that rebuilds its NMPC worker
def test_the_node_restarts_a_killed_worker(ros_env: dict[str, str], tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    from ros_harness import rclpy  # noqa: F401  - fails with the reason where rclpy is missing
    for key, value in ros_env.items():
        monkeypatch.setenv(key, value)
    result = sim_worker.run_worker_killed_node(FaultContext(out_dir=tmp_path, seed=0))
    assert result.injected and result.detected, result.detail
    assert result.detection_time_s <= sim_worker.NODE_DETECTION_BOUND_S
    assert result.behaviour_held and result.recovered, result.detail


def test_the_terminal_continuation_of_an_outage_resumes_where_it_was() -> None:
    """Past the plan's horizon (a dead worker) each tick continues the terminal-law nominal from its last
    whole step; it is the nominal a from-scratch roll-out from x̄_N gives."""
    from mavts_controller.controller_setup import build_tube_mpc
    from mavts_controller.state import LoadReference, LoadState

    ticking, fresh = build_tube_mpc(sim_worker.SPEC), build_tube_mpc(sim_worker.SPEC)
    state = LoadState(sim_worker.HOVER_POSITION_M, np.eye(3), np.zeros(3), np.zeros(3))
    reference = LoadReference(sim_worker.HOVER_POSITION_M + np.array([0.5, 0.0, 0.0]), np.eye(3))
    ticking.solve_mpc(state, reference, 0.0)
    for k in range(1, 500):
        out = ticking.feedback(state, [], 0.01 * k)
    fresh.adopt_plan(ticking.plan, reference)
    np.testing.assert_allclose(out.nominal.position_m, fresh.feedback(state, [], 4.99).nominal.position_m, atol=1e-12)
    assert np.linalg.norm(out.nominal.position_m - reference.position_m) < 0.5  # heading for the goal

"""Fault rows: the NMPC worker process is killed (SIGKILL) while the feedback runs on its plans.

``solver_worker_killed`` plays the controller node's part without ROS: it owns an :class:`MpcWorker`,
hands it the state at every MPC sample, adopts its plans into a feedback-side :class:`TubeMpcController`
and runs the feedback at 100 Hz, with the node's supervision rule (a dead worker is restarted at once,
at most ``max_restarts`` times). ``solver_worker_killed_node`` kills the worker of a running controller
node, found among the node's child processes in ``/proc``, and judges from the node's topics. Both kill
by pid from outside, as an OOM killer would.
"""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np

from mavts_bringup.faults import sim_sensor
from mavts_bringup.faults.model import FaultCase, FaultContext, FaultResult
from mavts_bringup.faults.sim_harness import Tick, setpoints_in_bounds
from mavts_controller.controller_setup import ControllerSpec, build_tube_mpc
from mavts_controller.mpc.worker import MpcRequest, MpcWorker
from mavts_controller.state import LoadReference, LoadState

SPEC = ControllerSpec(airframe="prototype_3quad", tilt_cos_band=(0.95, 1.0))
HOVER_POSITION_M = np.array([0.0, 0.0, -2.0])
START_TIMEOUT_S = 300.0
KILL_AT_S = 1.0
RUN_S = 30.0
FEEDBACK_PERIOD_S = 0.01
DETECTION_BOUND_S = 0.05
"""The owner polls ``alive`` at every feedback tick (10 ms); the kernel reaps a SIGKILLed child at once, so
within five ticks."""
RECOVERY_BOUND_S = 20.0
"""A restarted worker builds its NMPC from the solver cache: a process spawn, the CasADi imports and
loading the compiled solvers (measured 3-6 s on the 2-core test machine); 20 s leaves room for a loaded one.
Meanwhile the feedback follows the last plan, then the terminal laws past its horizon."""
MAX_FEEDBACK_GAP_S = 0.1
"""The feedback must not stall while the worker is down: no gap between setpoints longer than the node's
``state_timeout_s`` (0.1 s), the time after which the vehicles would be left without fresh setpoints."""


def longest_gap_s(start_s: float | None, times_s: list[float]) -> float:
    """Longest interval [s] from ``start_s`` through ``times_s`` (inf without a start or any time)."""
    if start_s is None or not times_s:
        return float("inf")
    return float(np.max(np.diff([start_s, *times_s])))


def _s(value: float | None, spec: str = ".2f") -> str:
    return "-" if value is None else format(value, spec)


def supervise(worker: MpcWorker, controller, state: LoadState, reference: LoadReference, run_s: float,
              kill_at_s: float | None) -> dict:
    """Run the owner's loop for ``run_s`` [s] (wall clock); kill the worker at ``kill_at_s``; return what it saw."""
    ticks: list[Tick] = []
    t0 = time.monotonic()
    next_sample = 0.0
    needs_reset = True
    killed_at = detected_at = replan_at = None
    plans_after = 0
    while (now := time.monotonic() - t0) < run_s:
        if kill_at_s is not None and killed_at is None and now >= kill_at_s:
            os.kill(worker.pid, signal.SIGKILL)
            killed_at = time.monotonic() - t0
        while (result := worker.poll()) is not None:
            if result.plan is not None:
                controller.adopt_plan(result.plan, result.reference)
                if detected_at is not None:
                    plans_after += 1
                    replan_at = replan_at if replan_at is not None else time.monotonic() - t0
        if not worker.alive and killed_at is not None and detected_at is None:
            detected_at = time.monotonic() - t0
            worker.restart()
            needs_reset = True
        if now >= next_sample and worker.submit(MpcRequest(state, reference, now, reset=needs_reset)):
            needs_reset = False
            next_sample = now + controller.sample_s
        elif now >= next_sample and worker.ready:
            next_sample = now + controller.sample_s
        if controller.plan is not None:
            out = controller.feedback(state, [], now)
            ticks.append(Tick(now, out.diagnostics, np.array([c.thrust_N for c in out.commands]),
                              np.array([c.rotation_cmd for c in out.commands])))
        if replan_at is not None and plans_after >= 3 and now > replan_at + 0.5:
            break
        time.sleep(max(0.0, FEEDBACK_PERIOD_S - (time.monotonic() - t0 - now)))
    return {"ticks": ticks, "killed_at": killed_at, "detected_at": detected_at, "replan_at": replan_at,
            "plans_after": plans_after}


def run_worker_killed(ctx: FaultContext) -> FaultResult:
    reference = LoadReference(position_m=HOVER_POSITION_M, rotation=np.eye(3), mode="flight")
    state = LoadState(HOVER_POSITION_M, np.eye(3), np.zeros(3), np.zeros(3))
    controller = build_tube_mpc(SPEC)
    worker = MpcWorker(SPEC)
    worker.start(START_TIMEOUT_S)
    first_pid = worker.pid
    try:
        seen = supervise(worker, controller, state, reference, RUN_S, KILL_AT_S)
    finally:
        worker.stop()
    killed, detected, replan = seen["killed_at"], seen["detected_at"], seen["replan_at"]
    ticks = [t for t in seen["ticks"] if killed is not None and t.t_s >= killed]
    outage = [t for t in ticks if replan is None or t.t_s < replan]
    in_bounds, why = setpoints_in_bounds(seen["ticks"], float(controller.airframe.vehicle.max_thrust_N))
    detection = None if detected is None or killed is None else detected - killed
    recovery = None if replan is None or killed is None else replan - killed
    gap = longest_gap_s(killed, [t.t_s for t in outage] + ([replan] if replan is not None else []))
    fed = gap <= MAX_FEEDBACK_GAP_S
    detail = (f"worker pid {first_pid} killed; seen dead after {_s(detection, '.3f')} s, restarted (pid "
              f"{worker.pid}, restart {worker.restarts} of {worker.max_restarts}); first plan {_s(recovery)} s after "
              f"the kill; feedback ticks in the outage {len(outage)}, longest gap {gap * 1e3:.0f} ms; setpoints "
              f"{'finite and in bounds' if in_bounds else why}")
    return FaultResult(name="solver_worker_killed", category="solver", injected=killed is not None,
                       detected=detection is not None and detection <= DETECTION_BOUND_S,
                       detection_time_s=detection, behaviour_held=in_bounds and fed and worker.restarts == 1,
                       recovered=recovery is not None and recovery <= RECOVERY_BOUND_S and seen["plans_after"] >= 3,
                       detail=detail, seed=ctx.seed)


CASE = FaultCase(
    name="solver_worker_killed", category="solver",
    fault="SIGKILL to the NMPC worker process (pid from MpcWorker.pid)",
    detection="the owner sees the process dead (MpcWorker.alive) at its next feedback tick: within 50 ms",
    reaction="restart at once, at most 3 times (MpcWorker.restart, ControllerStatus.mpc_worker_restarts); "
             "meanwhile the feedback follows the last plan, then the terminal laws past its horizon, setpoints "
             "finite and in bounds; restarts used up: the node holds (no new plans, status hold)",
    recovery="the restarted worker's plans are adopted again within 20 s (its build from the solver cache)",
    test="test/test_faults_solver.py::test_a_killed_worker_is_restarted", run=run_worker_killed)


def worker_pid_of(parent_pid: int) -> int:
    """The NMPC worker among ``parent_pid``'s children (a multiprocessing spawn child; not its resource tracker)."""
    children: list[int] = []
    for task in Path(f"/proc/{parent_pid}/task").iterdir():
        children += [int(pid) for pid in (task / "children").read_text().split()]
    for pid in children:
        try:
            command = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")
        except OSError:
            continue
        if b"spawn_main" in command:
            return pid
    raise RuntimeError(f"no NMPC worker among the children {children} of the controller (pid {parent_pid})")


NODE_WINDOW_S = RECOVERY_BOUND_S + 2.0


def run_worker_killed_node(ctx: FaultContext) -> FaultResult:
    from mavts_msgs.msg import ControllerStatus

    killed: dict = {}

    def kill(process) -> None:
        killed["pid"] = worker_pid_of(process.pid)
        os.kill(killed["pid"], signal.SIGKILL)
        killed["t"] = time.monotonic()

    seen = sim_sensor.drive(ctx, None, NODE_WINDOW_S, on_window=kill)
    t_kill = killed.get("t")
    status = [(t, m) for t, m in seen["status"] if t_kill is not None and t >= t_kill]
    report = next(((t, m) for t, m in status if m.mpc_worker_restarts >= 1), None)
    detection = None if report is None else report[0] - t_kill
    rebuilding = [m for _, m in status if "being rebuilt" in m.fallback_reason]
    solves_at_kill = status[0][1].mpc_solves if status else 0
    back = next(((t, m) for t, m in status if m.mpc_worker_restarts >= 1 and m.mpc_solves > solves_at_kill + 3
                 and m.fallback == ControllerStatus.FALLBACK_NONE), None)
    recovery = None if back is None else back[0] - t_kill
    gap = longest_gap_s(t_kill, [t for t, _ in seen["setpoints"]
                                 if t_kill is not None and t >= t_kill and (back is None or t <= back[0])])
    restarts = max((m.mpc_worker_restarts for _, m in status), default=0)
    detail = (f"worker pid {killed.get('pid')} killed; status showed the restart after {_s(detection)} s "
              f"({len(rebuilding)} statuses 'being rebuilt'), NMPC plans again {_s(recovery)} s after the kill; "
              f"longest setpoint gap meanwhile {gap * 1e3:.0f} ms; restarts {restarts}")
    return FaultResult(name="solver_worker_killed_node", category="solver", injected=t_kill is not None,
                       detected=detection is not None and detection <= NODE_DETECTION_BOUND_S,
                       detection_time_s=detection,
                       behaviour_held=bool(rebuilding) and gap <= MAX_FEEDBACK_GAP_S and restarts == 1,
                       recovered=recovery is not None and recovery <= RECOVERY_BOUND_S, detail=detail, seed=ctx.seed)


NODE_DETECTION_BOUND_S = 0.25
"""The node checks its worker at each status (10 Hz) and publishes the restart in that status: one period
plus transport, with a loaded machine's scheduling."""

NODE_CASE = FaultCase(
    name="solver_worker_killed_node", category="solver",
    fault="SIGKILL to the running controller node's NMPC worker (its spawn child, found in /proc)",
    detection="ControllerStatus.mpc_worker_restarts = 1 within 0.25 s (the node checks at each status)",
    reaction="restart at once; status shifted_previous 'being rebuilt' while the new worker builds; setpoints "
             "continue on the last plan, then the terminal laws (no gap > 0.1 s)",
    recovery="NMPC plans again (fallback none, solves counting) within 20 s",
    test="test/test_faults_solver.py::test_the_node_restarts_a_killed_worker", run=run_worker_killed_node, where="hil")

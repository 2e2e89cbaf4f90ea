"""The controller, or the Swarmlink node, is killed in a hover and restarted (respawned) at once.

The controller runs under :mod:`mavts_bringup.faults.hil_respawn` (as a node with ``respawn=True``); the
harness SIGKILLs the running instance. Judged from the recording: the vehicles' failsafe bridges the gap
(``vehicles/telemetry``); the restarted controller says it started its nominal from the measured state
(``controller/status.nominal_initialised``, and the first ``controller/nominal`` begins at the measured
``load/state``); while the load is airborne the commanded thrust of every vehicle (``plant/vehicle_commands``,
what the flight controllers track) changes by no more than a stated bound from one tick to the next, the
hand-back included;
the load is back at the goal afterwards. The Swarmlink row needs the two ends of the bus in two processes: on
the virtual bus the Swarmlink node shares its process with the simulated vehicles, so killing it would kill the
vehicles too. It runs over SocketCAN ``vcan0`` where that exists, else over ``mavts_tcp`` (the loopback TCP
CAN bus, :mod:`mavts_swarmlink.tcp_bus`) on a free port, whose hub the orchestrator starts. Its failsafe is
judged where the vehicles report it, on the bus (:mod:`mavts_bringup.faults.hil_bus_watch`): the
``vehicles/telemetry`` topic comes from the very node that is down.
"""
from __future__ import annotations

import bisect
import json
import math
import os
import signal
import time
from pathlib import Path

from mavts_swarmlink.protocol import DEFAULT_MAX_THRUST_N
from mavts_swarmlink.tcp_hub import free_port

from mavts_bringup.faults.hil_bus_watch import BusWatch
from mavts_bringup.faults.hil_flight import GOAL_M, GROUND_Z_M, first_after, hil_flight, read_topics
from mavts_bringup.faults.hil_node import DETECTION_BOUND_S, FAILSAFE_BIT, TILT_COS_MIN
from mavts_bringup.faults.hil_support import conclude, fmt
from mavts_bringup.faults.model import FaultContext, FaultResult
from mavts_bringup.hil_graph import RECORDING_DIR

NAME = "node_controller_restarted"
SWARMLINK_NAME = "node_swarmlink_restarted"
VCAN_DEVICE = Path("/sys/class/net/vcan0")
THRUST_JUMP_BOUND_N = 0.25 * DEFAULT_MAX_THRUST_N
"""Largest change of one vehicle's commanded thrust between consecutive commands [N] (a quarter of T_m)."""
NOMINAL_START_BOUND_M = 0.05
"""The restarted controller's first nominal, and the first after the hand-back, start this close to the
measured position [m]."""
COMMAND_GAP_S = 0.1
"""Commands further apart than this [s] straddle a stall of the simulated flight controllers: twice the
vehicle bridge's default ``keepalive_s`` (it republishes unchanged commands at least that often)."""
AIRBORNE_M = 0.05
"""Higher than this above the ground the load is airborne [m]."""
RESTART_TIMEOUT_S = 60.0
NOMINAL_LOG_LINE = "nominal started from the measured state"
BACK_AT_GOAL_TIMEOUT_S = 60.0
TOPICS = ("plant/vehicle_commands", "controller/status", "controller/nominal", "load/state", "vehicles/telemetry",
          "controller/setpoints")


def _starts(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.is_file() else []


def _stamp(t) -> float:
    return t.sec + t.nanosec * 1e-9


def _start_offset(plan, states: list) -> float | None:
    """Distance [m] from a NominalTrajectory's first pose to the recorded load position at its stamp t_k."""
    if plan is None or not plan.poses or not states:
        return None
    t_k = _stamp(plan.header.stamp)
    measured = min(states, key=lambda row: abs(_stamp(row[1].header.stamp) - t_k))[1].pose.position
    start = plan.poses[0].position
    return math.dist((start.x, start.y, start.z), (measured.x, measured.y, measured.z))


def _analyse(rows: dict, kill_s: float, restart_s: float | None) -> dict:
    commands, status, nominal, states = rows["plant/vehicle_commands"], rows["controller/status"], \
        rows["controller/nominal"], rows["load/state"]
    out: dict = {"kill_s": kill_s, "restart_s": restart_s}
    failsafe = first_after(rows["vehicles/telemetry"], kill_s,
                           lambda m: bool(m.vehicles) and all(v.status & FAILSAFE_BIT for v in m.vehicles))
    out["failsafe_after_s"] = None if failsafe is None else failsafe - kill_s
    first_setpoint = first_after(rows["controller/setpoints"], kill_s + 0.1, lambda m: True)
    out["setpoints_again_after_s"] = None if first_setpoint is None else first_setpoint - kill_s
    resumed = next((t for t, m in commands if t >= kill_s + 0.1 and m.tick), None)
    out["reengaged_after_s"] = None if resumed is None else resumed - kill_s
    heights = [(t, GROUND_Z_M - m.pose.position.z) for t, m in states if t >= kill_s - 1.0]
    heights_t_s = [t for t, _h in heights]

    def around(t_s: float) -> tuple[float, float]:
        """Load heights [m] of the last state at or before ``t_s`` and of the first one at or after it."""
        i = bisect.bisect_left(heights_t_s, t_s)
        after = heights[i][1] if i < len(heights) else 0.0
        before = heights[i - 1][1] if i > 0 and heights_t_s[i - 1] < t_s else after
        return before, after

    def airborne(t_s: float) -> bool:
        # in the air on both sides: on a loaded machine the recorder can miss states (best effort), and a
        # touchdown inside such a gap must not make the motors-off step look like one in flight
        return min(around(t_s)) > AIRBORNE_M

    # A step counts while the load is airborne: an outage longer than the failsafe's hold and descent lands
    # the load (motors off), and the hand-back is then a take-off from the ground, reported on its own.
    # A change across a stall of the simulated flight controllers (no command for longer than COMMAND_GAP_S:
    # their process did not run) is not one from a command to the next: their thrust ramps run on the
    # clock, so a stall skips part of the ramp. Such changes are reported on their own, with the stalls.
    window = [(t, m) for t, m in commands if kill_s - 1.0 <= t <= (resumed or kill_s) + 5.0]
    steps = [(airborne(t1), max(abs(b.thrust_n - a.thrust_n) for a, b in zip(m0.setpoints, m1.setpoints)), t1,
              t1 - t0) for (t0, m0), (t1, m1) in zip(window, window[1:]) if len(m0.setpoints) == len(m1.setpoints)]
    in_flight = [(step, t1) for up, step, t1, gap in steps if up and gap <= COMMAND_GAP_S]
    on_ground = [step for up, step, _t1, gap in steps if not up and gap <= COMMAND_GAP_S]
    stalls = [(gap, step) for _up, step, _t1, gap in steps if gap > COMMAND_GAP_S]
    out["command_stalls"] = len(stalls)
    out["longest_command_stall_s"] = max((gap for gap, _step in stalls), default=None)
    out["max_thrust_change_across_stall_n"] = max((step for _gap, step in stalls), default=None)
    largest = max(in_flight, default=None)
    out["max_thrust_step_n"] = None if largest is None else largest[0]
    out["max_thrust_step_after_kill_s"] = None if largest is None else largest[1] - kill_s
    out["max_thrust_step_heights_m"] = None if largest is None else around(largest[1])
    out["max_thrust_step_on_ground_n"] = max(on_ground) if on_ground else None
    gaps = [b - a for a, b in zip(heights_t_s, heights_t_s[1:])]
    out["load_state_largest_gap_s"] = max(gaps, default=None)
    # Motors-off setpoints from the restarted controller with the load in the air: recovery_ticks of them in
    # a row would re-engage the vehicles on zero thrust, so the controller must send none before its reference.
    out["motors_off_setpoints_after_restart"] = sum(
        1 for t, m in rows["controller/setpoints"] if restart_s is not None and t >= restart_s
        and t <= (resumed or restart_s) + 1.0 and all(s.thrust_n == 0.0 for s in m.setpoints) and airborne(t))
    out["motors_off_tracked_airborne"] = sum(
        1 for t, m in commands if t >= kill_s and all(s.thrust_n == 0.0 for s in m.setpoints) and airborne(t))
    out["tilt_cos_min"] = min((1.0 - 2.0 * (m.pose.orientation.x ** 2 + m.pose.orientation.y ** 2)
                               for t, m in states if kill_s <= t <= (resumed or kill_s) + 5.0), default=None)
    out["min_height_m"] = min((GROUND_Z_M - m.pose.position.z for t, m in states if t >= kill_s), default=None)
    if restart_s is not None:
        says = next((m for t, m in status if t >= restart_s and m.nominal_initialisations >= 1
                     and _stamp(m.nominal_initialised) >= restart_s), None)
        out["says_nominal_from_measured_state"] = says is not None
        out["nominal_start_offset_m"] = _start_offset(next((m for t, m in nominal if t >= restart_s), None), states)
    # the first plan once the vehicles track the setpoints again: its nominal starts where the load is
    out["nominal_at_reengage_offset_m"] = None if resumed is None else _start_offset(
        next((m for t, m in nominal if t >= resumed), None), states)
    end = [m.pose.position for t, m in states][-1:] or None
    out["final_goal_error_m"] = None if not end else math.dist((end[0].x, end[0].y, end[0].z), GOAL_M)
    return out


def _judge(d: dict) -> list[str]:
    failures = []
    if d["restart_s"] is None:
        failures.append("the controller was not restarted")
    if d["failsafe_after_s"] is None or d["failsafe_after_s"] > DETECTION_BOUND_S:
        failures.append(f"vehicles FAILSAFE after {d['failsafe_after_s']} s")
    if d["max_thrust_step_n"] is None or d["max_thrust_step_n"] > THRUST_JUMP_BOUND_N:
        failures.append(f"commanded thrust jumped {d['max_thrust_step_n']} N (bound {THRUST_JUMP_BOUND_N:.2f} N)")
    if d["restarted"] == "controller":
        if not d.get("says_nominal_from_measured_state"):
            failures.append("the restarted controller did not say it started from the measured state")
        if d.get("nominal_start_offset_m") is None or d["nominal_start_offset_m"] > NOMINAL_START_BOUND_M:
            failures.append(f"first nominal {d.get('nominal_start_offset_m')} m from the measured state")
    if d["nominal_at_reengage_offset_m"] is None or d["nominal_at_reengage_offset_m"] > NOMINAL_START_BOUND_M:
        failures.append(f"the nominal at the hand-back {d['nominal_at_reengage_offset_m']} m from the measured state")
    if d["tilt_cos_min"] is None or d["tilt_cos_min"] < TILT_COS_MIN:
        failures.append(f"tilt e3'R0e3 down to {d['tilt_cos_min']} (band from {TILT_COS_MIN})")
    if d["motors_off_setpoints_after_restart"]:
        failures.append(f"the restarted controller sent {d['motors_off_setpoints_after_restart']} motors-off "
                        "setpoints with the load airborne")
    if d["motors_off_tracked_airborne"]:
        failures.append(f"the flight controllers tracked {d['motors_off_tracked_airborne']} motors-off commands "
                        "with the load airborne")
    if d["reengaged_after_s"] is None:
        failures.append("the vehicles never took the restarted controller back")
    return failures


def run(ctx: FaultContext) -> FaultResult:
    return _run_restart(ctx, NAME, ("mavts_controller", "controller"), "virtual")


def swarmlink_can() -> str:
    """The ``--can`` of the Swarmlink row: ``socketcan:vcan0`` where it exists, else ``mavts_tcp`` on a free port."""
    return "socketcan:vcan0" if VCAN_DEVICE.exists() else f"mavts_tcp:{free_port()}"


def run_swarmlink(ctx: FaultContext) -> FaultResult:
    return _run_restart(ctx, SWARMLINK_NAME, ("mavts_swarmlink", "swarmlink"), swarmlink_can())


def _run_restart(ctx: FaultContext, name: str, node: tuple[str, str], can: str) -> FaultResult:
    starts_file = ctx.out_dir / f"{node[1]}_starts.jsonl"
    with hil_flight(ctx.out_dir, ctx.seed, respawn=node, can=can) as flight:
        watch = BusWatch(can) if node[1] == "swarmlink" else None
        try:
            if watch is not None:
                flight.spin(0.5)  # the vehicles' reports before the kill say which vehicles there are
            first = _starts(starts_file)[-1]
            kill_s = time.time()
            os.kill(first["pid"], signal.SIGKILL)
            flight.wait(lambda: len(_starts(starts_file)) >= 2, RESTART_TIMEOUT_S,
                        f"the {node[1]} node to be restarted")
            restart_s = _starts(starts_file)[-1]["started_s"]
            if node[1] == "controller":
                log = flight.out / "logs" / "controller.log"
                flight.wait(lambda: log.read_text(errors="replace").count(NOMINAL_LOG_LINE) >= 2, RESTART_TIMEOUT_S,
                            "the restarted controller's first nominal")
            try:
                if watch is not None:  # the failsafe hold keeps the load near the goal: wait for the hand-back itself
                    flight.wait(lambda: (fs := watch.all_failsafe_after(kill_s)) is not None
                                and watch.all_out_of_failsafe_after(fs) is not None, RESTART_TIMEOUT_S,
                                "the vehicles to leave their failsafe")
                flight.wait(flight.at_goal, BACK_AT_GOAL_TIMEOUT_S, "the load back at the goal")
            except RuntimeError:
                pass  # judged from the recording
            flight.spin(2.0)
        finally:
            if watch is not None:
                watch.stop()
    d = _analyse(read_topics(flight.out / RECORDING_DIR, TOPICS), kill_s, restart_s)
    d["restarted"] = node[1]
    if watch is not None:
        d["can"] = can  # which bus joined the two processes
        seen_s = watch.all_failsafe_after(kill_s)
        d["failsafe_after_s"] = None if seen_s is None else seen_s - kill_s
        d["failsafe_seen_on"] = "bus"
        d["bus_watch"] = {"status_frames": len(watch.statuses), "rejected": watch.rejected,
                          "errors": watch.bus_errors}
    failures = _judge(d)
    back = d["final_goal_error_m"] is not None and d["final_goal_error_m"] <= 0.15
    if not back:
        failures.append(f"not back at the goal ({d['final_goal_error_m']} m)")
    d["bounds"] = {"thrust_step_n": THRUST_JUMP_BOUND_N, "nominal_start_m": NOMINAL_START_BOUND_M,
                   "detection_s": DETECTION_BOUND_S}
    over = f"over {can}, failsafe seen on the bus: " if watch is not None else ""
    stalled = (f" ({d['command_stalls']} stalls of the simulated flight controllers, longest "
               f"{fmt(d['longest_command_stall_s'])} s, {fmt(d['max_thrust_change_across_stall_n'])} N across one)"
               if d["command_stalls"] else "")
    said = (f"nominal from the measured state ({fmt(d.get('nominal_start_offset_m'))} m), said so: "
            f"{d.get('says_nominal_from_measured_state')}; " if node[1] == "controller" else "")
    said += f"nominal at the hand-back {fmt(d['nominal_at_reengage_offset_m'])} m from the load; "
    detail = conclude(ctx.out_dir, d, failures, f"{over}failsafe {fmt(d['failsafe_after_s'])} s after the kill; restarted after "
              f"{fmt(None if d['restart_s'] is None else d['restart_s'] - kill_s)} s, setpoints again after "
              f"{fmt(d['setpoints_again_after_s'])} s, re-engaged after {fmt(d['reengaged_after_s'])} s; largest "
              f"thrust step {fmt(d['max_thrust_step_n'])} N{stalled}; {said}"
              f"lowest {fmt(d['min_height_m'])} m above ground, tilt e3'R0e3 >= {fmt(d['tilt_cos_min'])}; back at the goal ({fmt(d['final_goal_error_m'])} m)")
    return FaultResult(name=name, category="node", injected=True, detected=d["failsafe_after_s"] is not None,
                       detection_time_s=d["failsafe_after_s"], behaviour_held=not failures,
                       recovered=back and d["reengaged_after_s"] is not None, seed=ctx.seed, detail=detail)

"""The controller stops: frozen (SIGSTOP) for 0.2 s, for 1 s, then for good, in one hover at the goal.

Judged from the recording: the gap in ``controller/setpoints``; ``swarmlink/link_health.setpoints_stale``
(the Swarmlink side reports it); the FAILSAFE bit of each vehicle's telemetry (``vehicles/telemetry``, through
the bus); what the simulated flight controllers track (``plant/vehicle_commands``: Swarmlink tick, level
attitude, thrust); the load (``load/state``). A short freeze is ridden through at constant height and the
vehicles take the controller back only after ``RECOVERY_TICKS`` valid ticks; for good, they descend level at
the stated rate on their own and switch their motors off once landed.
"""
from __future__ import annotations

import math
import signal
import time

from mavts_swarmlink.protocol import (FAILSAFE_DESCENT_RATE_M_S, FAILSAFE_HOLD_S, FAILSAFE_LANDED_S, RECOVERY_TICKS,
                                      SETPOINT_TIMEOUT_S, TELEMETRY_RATE_HZ)

from mavts_bringup.faults.hil_flight import GROUND_Z_M, first_after, hil_flight, read_topics
from mavts_bringup.faults.hil_support import conclude
from mavts_bringup.faults.model import FaultContext, FaultResult
from mavts_bringup.hil_graph import RECORDING_DIR

NAME = "node_controller_stops"
FREEZES_S = (0.2, 1.0)
SETTLE_BETWEEN_S = 6.0
LANDING_WAIT_S = 25.0
SCHEDULING_SLACK_S = 0.05
"""Allowance for two loaded cores between a timer's due time and its callback [s]."""
DETECTION_BOUND_S = SETPOINT_TIMEOUT_S + 1.0 / TELEMETRY_RATE_HZ + SCHEDULING_SLACK_S
"""Setpoints stop -> every vehicle reports FAILSAFE on the bus, and the Swarmlink side reports the stop [s]."""
REENGAGE_BOUND_S = 0.5
"""SIGCONT -> every vehicle tracks the controller again [s]."""
HOLD_BAND_M = 0.15
"""Height change of the load while a freeze shorter than FAILSAFE_HOLD_S lasts [m]."""
RATE_BAND_M_S = 0.15
"""Measured descent rate within the stated rate ± this [m/s]."""
TILT_COS_MIN = 0.95
"""The load stays inside the scenario's tilt band during the descent and at touchdown (e3'R0e3)."""
TOPICS = ("controller/setpoints", "swarmlink/link_health", "vehicles/telemetry", "plant/vehicle_commands",
          "load/state")
FAILSAFE_BIT = 2  # VehicleTelemetry.STATUS_FAILSAFE


def _tilt_cos(state) -> float:
    q = state.pose.orientation
    return 1.0 - 2.0 * (q.x * q.x + q.y * q.y)


def _freeze(rows: dict, stop_s: float, cont_s: float | None) -> dict:
    """What the recording shows for one stop of the controller at ``stop_s`` (resumed at ``cont_s``)."""
    setpoints, health, telemetry = rows["controller/setpoints"], rows["swarmlink/link_health"], \
        rows["vehicles/telemetry"]
    commands, states = rows["plant/vehicle_commands"], rows["load/state"]
    out: dict = {"stop_s": stop_s, "cont_s": cont_s}
    stale_s = first_after(health, stop_s, lambda m: m.setpoints_stale)
    out["link_stale_after_s"] = None if stale_s is None else stale_s - stop_s
    vehicle_ids = sorted({v.vehicle_id for _, m in telemetry for v in m.vehicles})
    failsafe = {}
    for vid in vehicle_ids:
        t = first_after(telemetry, stop_s, lambda m, vid=vid: any(v.vehicle_id == vid and v.status & FAILSAFE_BIT
                                                                   for v in m.vehicles))
        failsafe[vid] = None if t is None else t - stop_s
    out["vehicle_failsafe_after_s"] = failsafe
    before = [m.tick for t, m in commands if t < stop_s and m.tick]
    out["last_tick_before"] = before[-1] if before else None
    z_stop = next((m.pose.position.z for t, m in reversed(states) if t <= stop_s), math.nan)
    if cont_s is None:
        return out
    first_set = first_after(setpoints, cont_s, lambda m: True)
    out["setpoints_resume_after_s"] = None if first_set is None else first_set - cont_s
    resumed = next(((t, m) for t, m in commands if t >= cont_s and m.tick), None)
    out["reengaged_after_s"] = None if resumed is None else resumed[0] - cont_s
    out["valid_ticks_before_reengage"] = None if resumed is None or out["last_tick_before"] is None else \
        (resumed[1].tick - out["last_tick_before"]) % 65536
    fresh_s = first_after(health, cont_s, lambda m: not m.setpoints_stale)
    out["link_fresh_after_s"] = None if fresh_s is None else fresh_s - cont_s
    end_s = resumed[0] if resumed else cont_s
    window = [m.pose.position.z for t, m in states if stop_s <= t <= end_s]
    out["max_height_change_m"] = max((abs(z - z_stop) for z in window), default=math.nan)
    return out


def _descent(rows: dict, stop_s: float) -> dict:
    """The controlled descent after the controller stopped for good."""
    states, commands = rows["load/state"], rows["plant/vehicle_commands"]
    touch = next(((t, m) for t, m in states if t >= stop_s + FAILSAFE_HOLD_S
                  and m.pose.position.z >= GROUND_Z_M - 0.005), None)
    out: dict = {"touchdown_after_s": None if touch is None else touch[0] - stop_s}
    if touch is None:
        return out
    # From four time constants of the profile on (it starts like the velocity loop's step response).
    steady = [m.linear_velocity.z for t, m in states if stop_s + FAILSAFE_HOLD_S + 2.0 <= t <= touch[0] - 0.1]
    last = [m for t, m in states if t < touch[0]]
    out["descent_rate_mean_m_s"] = sum(steady) / len(steady) if steady else None
    out["descent_rate_range_m_s"] = [min(steady), max(steady)] if steady else None
    out["touchdown_speed_m_s"] = last[-1].linear_velocity.z if last else None
    out["tilt_cos_min"] = min((_tilt_cos(m) for t, m in states if stop_s <= t <= touch[0]), default=None)
    out["tilt_cos_touchdown"] = _tilt_cos(last[-1]) if last else None
    failsafe_cmds = [m for t, m in commands if stop_s + SETPOINT_TIMEOUT_S + SCHEDULING_SLACK_S <= t <= touch[0]]
    out["commands_level"] = bool(failsafe_cmds) and all(
        abs(s.attitude.x) < 1e-9 and abs(s.attitude.y) < 1e-9 for m in failsafe_cmds for s in m.setpoints)
    thrusts = [s.thrust_n for m in failsafe_cmds for s in m.setpoints]
    out["thrust_range_n"] = [min(thrusts), max(thrusts)] if thrusts else None
    off = next((t for t, m in commands if t >= touch[0] and all(s.thrust_n == 0.0 for s in m.setpoints)), None)
    out["motors_off_after_touchdown_s"] = None if off is None else off - touch[0]
    return out


def _judge(freezes: list[dict], descent: dict) -> tuple[list[str], float | None]:
    failures = []
    detections = []
    for f in freezes:
        label = "for good" if f["cont_s"] is None else f"{f['cont_s'] - f['stop_s']:.1f} s"
        times = list(f["vehicle_failsafe_after_s"].values()) + [f["link_stale_after_s"]]
        if not times or any(t is None or t > DETECTION_BOUND_S for t in times):
            failures.append(f"{label}: detection {times} over {DETECTION_BOUND_S:.3f} s")
        detections += [t for t in times if t is not None]
        if f["cont_s"] is None:
            continue
        if f["reengaged_after_s"] is None or f["reengaged_after_s"] > REENGAGE_BOUND_S:
            failures.append(f"{label}: re-engaged after {f['reengaged_after_s']} s")
        if f["valid_ticks_before_reengage"] is None or f["valid_ticks_before_reengage"] < RECOVERY_TICKS:
            failures.append(f"{label}: re-engaged after {f['valid_ticks_before_reengage']} valid ticks")
        if f["link_fresh_after_s"] is None:
            failures.append(f"{label}: the Swarmlink side never reported the setpoints back")
        if not f["max_height_change_m"] <= HOLD_BAND_M:
            failures.append(f"{label}: height changed {f['max_height_change_m']:.3f} m")
    d = descent
    if d.get("touchdown_after_s") is None:
        failures.append("for good: no touchdown")
    else:
        rate, lo_hi = d["descent_rate_mean_m_s"], d["descent_rate_range_m_s"]
        if rate is None or abs(rate - FAILSAFE_DESCENT_RATE_M_S) > RATE_BAND_M_S or \
                lo_hi[1] > FAILSAFE_DESCENT_RATE_M_S + RATE_BAND_M_S:
            failures.append(f"descent rate {rate} m/s (range {lo_hi})")
        if d["touchdown_speed_m_s"] is None or d["touchdown_speed_m_s"] > FAILSAFE_DESCENT_RATE_M_S + RATE_BAND_M_S:
            failures.append(f"touchdown at {d['touchdown_speed_m_s']} m/s")
        if d["tilt_cos_min"] is None or d["tilt_cos_min"] < TILT_COS_MIN:
            failures.append(f"tilt e3'R0e3 down to {d['tilt_cos_min']}")
        if not d["commands_level"]:
            failures.append("failsafe attitude not level")
        if d["motors_off_after_touchdown_s"] is None:
            failures.append("motors never off after touchdown")
    return failures, max(detections) if detections else None


def run(ctx: FaultContext) -> FaultResult:
    marks: list[tuple[float, float | None]] = []
    with hil_flight(ctx.out_dir, ctx.seed) as flight:
        for duration in FREEZES_S:
            stop = flight.signal("controller", signal.SIGSTOP)
            time.sleep(duration)
            marks.append((stop, flight.signal("controller", signal.SIGCONT)))
            flight.spin(SETTLE_BETWEEN_S)
        marks.append((flight.signal("controller", signal.SIGSTOP), None))
        try:
            flight.wait(flight.landed, LANDING_WAIT_S, "the failsafe landing")
        except RuntimeError:
            pass  # judged from the recording: no touchdown is a failing row
        flight.spin(FAILSAFE_LANDED_S + 2.0)  # motors off after the landing detector's time
        flight.signal("controller", signal.SIGKILL)  # stopped for good: nothing else would end it
    rows = read_topics(flight.out / RECORDING_DIR, TOPICS)
    freezes = [_freeze(rows, stop, cont) for stop, cont in marks]
    descent = _descent(rows, marks[-1][0])
    failures, detection = _judge(freezes, descent)
    record = {"bounds": {"detection_s": DETECTION_BOUND_S, "reengage_s": REENGAGE_BOUND_S,
                         "hold_band_m": HOLD_BAND_M, "rate_m_s": FAILSAFE_DESCENT_RATE_M_S,
                         "rate_band_m_s": RATE_BAND_M_S, "recovery_ticks": RECOVERY_TICKS},
              "freezes": freezes, "descent": descent}
    short = [f for f in freezes if f["cont_s"] is not None]
    recovered = all(f.get("reengaged_after_s") is not None for f in short) and \
        descent.get("motors_off_after_touchdown_s") is not None
    detail = (f"failsafe and setpoints_stale within {detection if detection is not None else float('nan'):.3f} s; "
              + "; ".join(f"{f['cont_s'] - f['stop_s']:.1f} s: re-engaged after {f['reengaged_after_s']:.3f} s "
                          f"({f['valid_ticks_before_reengage']} ticks), height {f['max_height_change_m']:.3f} m"
                          for f in short if f.get("reengaged_after_s") is not None)
              + (f"; for good: level descent at {descent['descent_rate_mean_m_s']:.2f} m/s, touchdown "
                 f"{descent['touchdown_speed_m_s']:.2f} m/s after {descent['touchdown_after_s']:.1f} s"
                 if descent.get("descent_rate_mean_m_s") is not None else "; for good: no descent seen"))
    detail = conclude(ctx.out_dir, record, failures, detail)
    return FaultResult(name=NAME, category="node", injected=True,
                       detected=detection is not None and all(f["link_stale_after_s"] is not None for f in freezes),
                       detection_time_s=detection, behaviour_held=not failures, recovered=recovered,
                       min_obstacle_clearance_m=None, seed=ctx.seed, detail=detail)

"""One vehicle's telemetry and heartbeats stop: its simulated CAN transmitter goes silent in a hover.

The injection is the simulator's failure interface: the vehicle bridge's run-time parameter
``silent_vehicle_ids`` (set by the harness through the parameter service, as ``ros2 param set`` would). The
vehicle still hears its setpoints. Judged from the recording: ``swarmlink/link_health`` (the vehicle marked
offline, the others online throughout), ``decision/events`` and ``reference`` (the controller is told: HOLD
where the load is, LANDING after ``offline_hold_s``), ``load/state`` (landed where it held); after the landing
the transmitter comes back and the vehicle is online again.
"""
from __future__ import annotations

import math
import time

from mavts_swarmlink.protocol import HEARTBEAT_PERIOD_S, OFFLINE_TIMEOUT_S
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from mavts_bringup.faults.hil_flight import GROUND_Z_M, NAMESPACE, Flight, first_after, hil_flight, read_topics
from mavts_bringup.faults.hil_support import conclude, fmt
from mavts_bringup.faults.model import FaultContext, FaultResult
from mavts_bringup.hil_graph import RECORDING_DIR

NAME = "link_vehicle_silent"
SILENT_VEHICLE = 2
OFFLINE_HOLD_S = 2.0
"""The decision node's ``offline_hold_s`` (its default): HOLD this long, then LANDING [s]."""
POLL_PERIOD_S = 0.01
SCHEDULING_SLACK_S = 0.05
DETECTION_BOUND_S = OFFLINE_TIMEOUT_S + POLL_PERIOD_S + SCHEDULING_SLACK_S
"""Silent -> marked offline on swarmlink/link_health [s] (3 missed heartbeats + one poll + slack)."""
REACTION_BOUND_S = 0.2
"""Marked offline -> reference in HOLD [s]."""
LANDING_BAND_S = 0.2
"""HOLD -> LANDING comes OFFLINE_HOLD_S after the offline report, within this [s] (10 Hz decision timer)."""
BACK_ONLINE_BOUND_S = HEARTBEAT_PERIOD_S + POLL_PERIOD_S + SCHEDULING_SLACK_S
"""Transmitter back -> online again [s]."""
LANDED_HORIZONTAL_M = 0.3
"""Touchdown this close to where the load held (a "land here") [m]."""
LANDING_TIMEOUT_S = 60.0
TOPICS = ("swarmlink/link_health", "reference", "decision/events", "load/state")
HOLD, LANDING, IDLE = 3, 4, 0  # mavts_msgs/FlightMode


def _set_silent(flight: Flight, vehicle_ids: list[int]) -> float:
    """Set the bridge's ``silent_vehicle_ids``; returns the time the request went out."""
    client = flight.node.create_client(SetParameters, f"{NAMESPACE}/vehicle_bridge/set_parameters")
    try:
        flight.wait(client.service_is_ready, 20.0, "the vehicle bridge's parameter service")
        value = ParameterValue(type=ParameterType.PARAMETER_INTEGER_ARRAY, integer_array_value=vehicle_ids)
        sent_s = time.time()
        future = client.call_async(SetParameters.Request(parameters=[Parameter(name="silent_vehicle_ids",
                                                                               value=value)]))
        flight.wait(future.done, 10.0, "the parameter to be set")
        if not future.result().results[0].successful:
            raise RuntimeError(f"silent_vehicle_ids refused: {future.result().results[0].reason}")
        return sent_s
    finally:
        flight.node.destroy_client(client)


def _online(message, node_id: int) -> bool:
    return any(n.node_id == node_id and n.online for n in message.nodes)


def _analyse(rows: dict, silent_s: float, back_s: float) -> dict:
    health, refs, events, states = rows["swarmlink/link_health"], rows["reference"], rows["decision/events"], \
        rows["load/state"]
    out: dict = {"silent_s": silent_s, "back_s": back_s}
    offline_s = first_after(health, silent_s, lambda m: not _online(m, SILENT_VEHICLE))
    out["offline_after_s"] = None if offline_s is None else offline_s - silent_s
    others = sorted({n.node_id for _, m in health for n in m.nodes} - {SILENT_VEHICLE})
    out["others_always_online"] = bool(others) and all(_online(m, v) for t, m in health if t >= silent_s
                                                       for v in others)
    told = first_after(events, silent_s, lambda m: f"[{SILENT_VEHICLE}] offline" in m.data)
    out["event_after_s"] = None if told is None else told - silent_s
    hold_s = first_after(refs, silent_s, lambda m: m.mode.mode == HOLD)
    land_s = first_after(refs, silent_s, lambda m: m.mode.mode == LANDING)
    idle_s = first_after(refs, silent_s, lambda m: m.mode.mode == IDLE)
    out["hold_after_offline_s"] = None if hold_s is None or offline_s is None else hold_s - offline_s
    out["landing_after_offline_s"] = None if land_s is None or offline_s is None else land_s - offline_s
    out["idle_after_silent_s"] = None if idle_s is None else idle_s - silent_s
    if hold_s is not None:
        held = next(m for t, m in refs if t >= hold_s).target_pose.position
        at_hold = next((m.pose.position for t, m in states if t >= hold_s), None)
        out["hold_offset_m"] = None if at_hold is None else math.dist((held.x, held.y, held.z),
                                                                      (at_hold.x, at_hold.y, at_hold.z))
        end = [m.pose.position for t, m in states if t <= back_s]
        out["landed_z_m"] = end[-1].z if end else None
        out["landed_from_hold_m"] = math.dist((held.x, held.y), (end[-1].x, end[-1].y)) if end else None
    again = first_after(health, back_s, lambda m: _online(m, SILENT_VEHICLE))
    out["online_again_after_s"] = None if again is None else again - back_s
    return out


def _judge(d: dict) -> list[str]:
    failures = []
    if d["offline_after_s"] is None or d["offline_after_s"] > DETECTION_BOUND_S:
        failures.append(f"offline after {d['offline_after_s']} s (bound {DETECTION_BOUND_S:.2f} s)")
    if not d["others_always_online"]:
        failures.append("another vehicle went offline")
    if d["event_after_s"] is None:
        failures.append("the decision node did not report the offline vehicle")
    if d["hold_after_offline_s"] is None or d["hold_after_offline_s"] > REACTION_BOUND_S:
        failures.append(f"HOLD {d['hold_after_offline_s']} s after the offline report")
    if d["landing_after_offline_s"] is None or abs(d["landing_after_offline_s"] - OFFLINE_HOLD_S) > LANDING_BAND_S:
        failures.append(f"LANDING {d['landing_after_offline_s']} s after the offline report")
    if d["idle_after_silent_s"] is None or d.get("landed_z_m") is None or abs(d["landed_z_m"] - GROUND_Z_M) > 0.05:
        failures.append(f"not landed (IDLE after {d['idle_after_silent_s']} s, z {d.get('landed_z_m')})")
    elif d["landed_from_hold_m"] > LANDED_HORIZONTAL_M:
        failures.append(f"landed {d['landed_from_hold_m']:.2f} m from where it held")
    if d.get("hold_offset_m") is None or d["hold_offset_m"] > 0.1:
        failures.append(f"HOLD target {d.get('hold_offset_m')} m from the load")
    return failures


def run(ctx: FaultContext) -> FaultResult:
    with hil_flight(ctx.out_dir, ctx.seed) as flight:
        silent_s = _set_silent(flight, [SILENT_VEHICLE])
        try:
            flight.wait(flight.landed, LANDING_TIMEOUT_S, "the landing after the vehicle went offline")
        except RuntimeError:
            pass  # judged from the recording
        flight.spin(3.0)  # LANDING -> IDLE once at rest
        back_s = _set_silent(flight, [0])
        flight.spin(2.0)
    d = _analyse(read_topics(flight.out / RECORDING_DIR, TOPICS), silent_s, back_s)
    failures = _judge(d)
    d["bounds"] = {"detection_s": DETECTION_BOUND_S, "reaction_s": REACTION_BOUND_S, "hold_s": OFFLINE_HOLD_S,
                   "back_online_s": BACK_ONLINE_BOUND_S}
    detail = conclude(ctx.out_dir, d, failures, f"vehicle {SILENT_VEHICLE} offline after {fmt(d['offline_after_s'])} s, others online; decision "
              f"HOLD +{fmt(d['hold_after_offline_s'])} s, LANDING +{fmt(d['landing_after_offline_s'])} s, IDLE "
              f"{fmt(d['idle_after_silent_s'])} s after the silence, {fmt(d.get('landed_from_hold_m'))} m from the "
              f"hold; back online {fmt(d['online_again_after_s'])} s after its transmitter")
    back = d["online_again_after_s"] is not None and d["online_again_after_s"] <= BACK_ONLINE_BOUND_S
    landed = d["idle_after_silent_s"] is not None
    return FaultResult(name=NAME, category="link", injected=True, detected=d["offline_after_s"] is not None,
                       detection_time_s=d["offline_after_s"], behaviour_held=not failures, recovered=landed and back,
                       seed=ctx.seed, detail=detail)

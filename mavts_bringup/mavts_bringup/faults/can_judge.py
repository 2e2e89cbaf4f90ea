"""Run one CAN row on the offline rig and judge it from what the endpoints exposed.

A row arms the vehicles, lets the link settle, applies its faults in ``[start_s, end_s)`` and runs on until
``end_s + tail_s``. Detection time: per endpoint, from the first injection that endpoint could notice to the
first report it gave (a rejected frame or abandoned group counted, a transmit or receive error, its bus
down, a vehicle in FAILSAFE, a vehicle offline at the load); the row reports the slowest endpoint. Recovery
time: from ``end_s`` until every vehicle is ARMED, online at the load and every bus is up, and stays so to
the end of the run.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Callable

from mavts_swarmlink.protocol import SETPOINT_TIMEOUT_S, Kind, NodeMode, parse_can_id

from mavts_bringup.faults.can_bus import CanFault, Injection
from mavts_bringup.faults.can_rig import DT_S, CanRig, follows, reason_totals
from mavts_bringup.faults.model import FaultContext, FaultResult

ARM_AT_S = 0.3
FAULT_START_S = 1.0
TAIL_S = 1.5
SWAPS = ({Kind.TICK, Kind.SP_ATT}, {Kind.TICK, Kind.SP_RATE})
"""A setpoint part before its tick, or a tick before the parts of the previous one: the vehicle counts it."""

CountCheck = Callable[[CanRig, float, float], tuple[list[str], str, int]]
"""(rig, start_s, end_s) -> (problems, summary for the table, frames lost or refused)."""


@dataclass(frozen=True)
class CanScenario:
    """The injection and the bounds one CAN row promises.

    Attributes
    ----------
    faults : per endpoint name (``load``, ``vehicle1`` ...), the faults, given (start_s, end_s).
    duration_s : how long the faults last [s].
    detection_bound_s, recovery_bound_s : the promised bounds [s].
    noticeable : which injections an endpoint can notice: ``"frame"`` (a lost setpoint, tick or telemetry
        frame), ``"stream"`` (a frame of any stream it checks), ``"swap"`` (a vehicle's tick and one of its
        setpoint parts arriving in swapped order) or ``"all"``.
    failsafe : ``"never"`` (no vehicle may leave ARMED), ``"allowed"`` or ``"expected"`` (every vehicle
        enters FAILSAFE within the setpoint timeout and one poll).
    counts : the row's own check of the counters against what was injected.
    unaffected : endpoints the fault cannot harm, so no report is due from them (the load for a reorder
        within one poll: it assembles telemetry parts in any order).
    """

    faults: Callable[[float, float], dict[str, tuple[CanFault, ...]]]
    duration_s: float
    detection_bound_s: float
    recovery_bound_s: float
    noticeable: str
    failsafe: str
    counts: CountCheck
    unaffected: tuple[str, ...] = ()


def _noticeable(scenario: CanScenario, endpoint: str, entry: Injection) -> bool:
    if scenario.noticeable == "all" or entry.arbitration_id is None:
        return True
    if scenario.noticeable == "swap":
        return (entry.action == "overtook" and endpoint != "load"
                and {parse_can_id(entry.arbitration_id)[0], parse_can_id(entry.overtaken_id)[0]} in SWAPS
                and follows(endpoint, entry.arbitration_id) and follows(endpoint, entry.overtaken_id))
    return follows(endpoint, entry.arbitration_id, per_frame=scenario.noticeable == "frame")


def detection_time(rig: CanRig, scenario: CanScenario, start_s: float) -> tuple[float | None, dict[str, float]]:
    """Slowest endpoint's time from its first noticeable injection to its first report (None: one never
    reported), and each endpoint's time."""
    before = [s for s in rig.timeline if s.time_s < start_s][-1]
    per_endpoint: dict[str, float] = {}
    for name, injector in rig.injectors.items():
        noticed = [e.time_s for e in injector.log if e.time_s >= start_s and _noticeable(scenario, name, e)]
        if not noticed or name in scenario.unaffected:
            continue
        for snapshot in rig.timeline:
            if snapshot.time_s < noticed[0]:
                continue
            reported = (snapshot.problems[name] > before.problems[name] or not snapshot.bus_up[name]
                        or (name == "load" and not all(snapshot.online.values()))
                        or (name != "load" and snapshot.modes[int(name.removeprefix("vehicle"))] == NodeMode.FAILSAFE))
            if reported:
                per_endpoint[name] = round(snapshot.time_s - noticed[0], 9)
                break
        else:
            return None, per_endpoint
    return (max(per_endpoint.values()) if per_endpoint else None), per_endpoint


def recovery_time(rig: CanRig, end_s: float) -> float | None:
    """From ``end_s`` until all vehicles are ARMED and online and all buses up, for good (None: never)."""
    recovered_at = None
    for snapshot in rig.timeline:
        if snapshot.time_s < end_s:
            continue
        normal = (all(m == NodeMode.ARMED for m in snapshot.modes.values()) and all(snapshot.online.values())
                  and all(snapshot.bus_up.values()))
        if normal and recovered_at is None:
            recovered_at = snapshot.time_s
        elif not normal:
            recovered_at = None
    return None if recovered_at is None else round(max(0.0, recovered_at - end_s), 9)


def failsafe_problems(rig: CanRig, scenario: CanScenario, start_s: float) -> list[str]:
    entered = {v: next((s.time_s for s in rig.timeline if s.time_s >= start_s and s.modes[v] == NodeMode.FAILSAFE),
                       None) for v in rig.vehicles}
    if scenario.failsafe == "never":
        return [f"vehicle {v} entered FAILSAFE at {t:.2f} s" for v, t in entered.items() if t is not None]
    if scenario.failsafe == "expected":
        bound = start_s + SETPOINT_TIMEOUT_S + 2 * DT_S
        return [f"vehicle {v} not in FAILSAFE by {bound:.2f} s (entered {t})" for v, t in entered.items()
                if t is None or t > bound + 1e-9]
    return []


def run_scenario(name: str, scenario: CanScenario, ctx: FaultContext) -> FaultResult:
    start_s, end_s = FAULT_START_S, FAULT_START_S + scenario.duration_s
    with CanRig(scenario.faults(start_s, end_s), ctx.seed) as rig:
        rig.run_until(ARM_AT_S)
        rig.arm()
        rig.run_until(start_s)
        ready = rig.timeline[-1]
        problems: list[str] = []
        if not (all(m == NodeMode.ARMED for m in ready.modes.values()) and all(ready.online.values())):
            problems.append(f"not ARMED and online before the fault: {ready.modes}, {ready.online}")
        rig.run_until(end_s + TAIL_S)
    detected_s, per_endpoint = detection_time(rig, scenario, start_s)
    recovered_s = recovery_time(rig, end_s)
    count_problems, summary, lost = scenario.counts(rig, start_s, end_s)
    problems += count_problems + failsafe_problems(rig, scenario, start_s) + rig.unaccounted() + rig.violations
    if detected_s is not None and detected_s > scenario.detection_bound_s + 1e-9:
        problems.append(f"detected after {detected_s:.3f} s > {scenario.detection_bound_s} s")
    if recovered_s is not None and recovered_s > scenario.recovery_bound_s + 1e-9:
        problems.append(f"recovered after {recovered_s:.3f} s > {scenario.recovery_bound_s} s")
    injections = {n: dict(i.counts()) for n, i in rig.injectors.items()}
    record = {"row": name, "seed": ctx.seed, "fault_s": [start_s, end_s], "injections": injections,
              "reasons": {n: dict(c) for n, c in reason_totals(rig).items()},
              "tx_errors": {n: e.tx_errors for n, e in rig.endpoints().items()},
              "rx_errors": {n: e.rx_errors for n, e in rig.endpoints().items()},
              "bus": {n: {"failures": b.failures, "reopens": b.reopens} for n, b in rig.buses.items()},
              "detection_s": per_endpoint, "recovery_s": recovered_s, "applied_setpoints": rig.applied,
              "problems": problems}
    (ctx.out_dir / "can_row.json").write_text(json.dumps(record, indent=2) + "\n")
    margins = {}
    if detected_s is not None:
        margins["detection_s"] = scenario.detection_bound_s - detected_s
    if recovered_s is not None:
        margins["recovery_s"] = scenario.recovery_bound_s - recovered_s
    recovery_text = "never" if recovered_s is None else f"{recovered_s:.3f} s"
    detail = f"{summary}; recovered after {recovery_text}; {rig.applied} setpoints applied, all valid"
    if problems:
        detail = f"{summary}; recovered after {recovery_text}; " + "; ".join(problems[:3])
    injected = any(injector.log for injector in rig.injectors.values())
    return FaultResult(name=name, category="can", injected=injected, detected=detected_s is not None,
                       detection_time_s=detected_s, behaviour_held=not problems, recovered=recovered_s is not None,
                       lost=lost, margins=margins, detail=detail, seed=ctx.seed)

"""Fault rows of the CAN bus and its frames (category ``can``), run offline on :mod:`.can_rig`.

Each row wraps the endpoints' virtual buses in :class:`~mavts_bringup.faults.can_bus.FaultyBus` (the load's,
the vehicles', or all), runs the rig and judges from the endpoints' counters by reason, transmit errors,
bus state, modes, online flags and applied setpoints (:mod:`.can_judge`). The fuzz row runs
:mod:`.can_fuzz`, the implementation ``test/test_swarmlink_fuzz.py`` drives too.
"""
from __future__ import annotations

import sys

from mavts_swarmlink.bus import MAX_REOPEN_BACKOFF_S
from mavts_swarmlink.protocol import HEARTBEAT_PERIOD_S, OFFLINE_TIMEOUT_S, RECOVERY_TICKS, NodeMode
from mavts_swarmlink.reasons import Reason

from mavts_bringup.faults.can_bus import CanFault, FaultKind
from mavts_bringup.faults.can_fuzz import FUZZ_BATCHES, run_fuzz
from mavts_bringup.faults.can_judge import CanScenario, run_scenario
from mavts_bringup.faults.can_rig import DT_S, CanRig, endpoint_names, follows
from mavts_bringup.faults.model import FaultCase, FaultContext, FaultResult

TEST = "test/test_faults_can.py"
RECOVERY_BOUND_S = RECOVERY_TICKS * DT_S + HEARTBEAT_PERIOD_S + DT_S
"""10 consecutive whole ticks back to ARMED, one heartbeat back online, one poll [s] (0.21 s)."""
SEQUENCE_REASONS = (Reason.OUT_OF_ORDER.value, Reason.STALE.value, Reason.DUPLICATE.value, Reason.INCOMPLETE.value)
MALFORMED_REASONS = (Reason.UNKNOWN_ID.value, Reason.WRONG_LENGTH.value, Reason.CORRUPT.value,
                     Reason.OUT_OF_RANGE.value)


def _everywhere(kind: FaultKind, **options):
    return lambda start, end: {n: (CanFault(kind, start, end, **options),) for n in endpoint_names()}


def _sum(rig: CanRig, names: tuple[str, ...]) -> int:
    return sum(e.counters[r] for e in rig.endpoints().values() for r in names)


def _injected(rig: CanRig, action: str, stream_only: bool | None = None) -> dict[str, int]:
    """Per endpoint, injections of ``action`` (only on streams it checks when ``stream_only`` is set)."""
    return {n: sum(1 for e in i.log if e.action == action and (
        stream_only is None or follows(n, e.arbitration_id, per_frame=False))) for n, i in rig.injectors.items()}


def _counted(rig: CanRig, reasons: tuple[str, ...]) -> dict[str, int]:
    return {n: sum(e.counters[r] for r in reasons) for n, e in rig.endpoints().items()}


def _must_match(what: str, injected: dict[str, int], counted: dict[str, int]) -> list[str]:
    return [f"{n}: {what} injected {injected[n]}, counted {counted[n]}" for n in injected if injected[n] != counted[n]]


def _drops(rig: CanRig, start_s: float, end_s: float) -> tuple[list[str], str, int]:
    dropped = sum(_injected(rig, "dropped").values())
    malformed = _sum(rig, MALFORMED_REASONS + (Reason.DUPLICATE.value,))
    noticed = _sum(rig, (Reason.INCOMPLETE.value, Reason.OUT_OF_ORDER.value, Reason.STALE.value))
    problems = [f"{malformed} frames counted malformed or duplicate; drops make none"] if malformed else []
    if not noticed:
        problems.append("no incomplete or out-of-order count")
    return problems, f"{dropped} frames dropped; {noticed} counted incomplete/out of order", dropped


def _duplicates(rig: CanRig, start_s: float, end_s: float) -> tuple[list[str], str, int]:
    injected = _injected(rig, "duplicated", stream_only=True)
    problems = _must_match("duplicates", injected, _counted(rig, (Reason.DUPLICATE.value,)))
    if _sum(rig, MALFORMED_REASONS):
        problems.append("frames counted malformed; duplicates are well-formed")
    total = sum(_injected(rig, "duplicated").values())
    return problems, f"{total} frames duplicated, {sum(injected.values())} on checked streams, all counted duplicate", 0


def _reorders(rig: CanRig, start_s: float, end_s: float) -> tuple[list[str], str, int]:
    moved = sum(_injected(rig, "reordered").values())
    sequence = _sum(rig, SEQUENCE_REASONS)
    problems = [] if sequence else ["no sequence reason counted"]
    if _sum(rig, MALFORMED_REASONS):
        problems.append("frames counted malformed; reordered frames are well-formed")
    return problems, f"{moved} frames moved; {sequence} counted out of order/stale/duplicate/incomplete", 0


def _bitflips(rig: CanRig, start_s: float, end_s: float) -> tuple[list[str], str, int]:
    injected = _injected(rig, "flipped")
    problems = _must_match("bit-flipped frames", injected, _counted(rig, (Reason.CORRUPT.value,)))
    if _sum(rig, (Reason.UNKNOWN_ID.value, Reason.WRONG_LENGTH.value)):
        problems.append("frames counted unknown id or wrong length; flips keep id and length")
    return problems, f"{sum(injected.values())} frames bit-flipped, all counted corrupt", sum(injected.values())


def _garbage(rig: CanRig, start_s: float, end_s: float) -> tuple[list[str], str, int]:
    injected = _injected(rig, "garbage")
    counted = _counted(rig, MALFORMED_REASONS)
    problems = _must_match("garbage frames", injected, counted)
    by_reason = {r: _sum(rig, (r,)) for r in MALFORMED_REASONS}
    text = ", ".join(f"{v} {k}" for k, v in by_reason.items() if v)
    return problems, f"{sum(injected.values())} garbage frames: {text}", sum(injected.values())


def _tx_refusals(action: str):
    def check(rig: CanRig, start_s: float, end_s: float) -> tuple[list[str], str, int]:
        injected = _injected(rig, action)
        counted = {n: e.tx_errors for n, e in rig.endpoints().items()}
        problems = _must_match("refused sends", injected, counted)
        offline_by = start_s + OFFLINE_TIMEOUT_S + HEARTBEAT_PERIOD_S + DT_S
        if injected["vehicle1"] and not any(not all(s.online.values()) for s in rig.timeline
                                            if start_s <= s.time_s <= offline_by):
            problems.append(f"the load did not see the silent vehicles offline by {offline_by:.2f} s")
        if not injected["vehicle1"] and not any(NodeMode.FAILSAFE in s.modes.values() for s in rig.timeline):
            problems.append("no FAILSAFE")
        queued = sum(_injected(rig, "queued").values())
        first = f" after {queued} queued" if queued else ""
        return problems, f"{sum(injected.values())} sends refused{first}, all counted in tx_errors", \
            sum(injected.values())
    return check


def _gone(rig: CanRig, start_s: float, end_s: float) -> tuple[list[str], str, int]:
    problems = []
    for name, bus in rig.buses.items():
        if bus.failures < 1 or bus.reopens < 1:
            problems.append(f"{name}: bus failed {bus.failures} times, reopened {bus.reopens}")
    up_again = next((s.time_s for s in rig.timeline if s.time_s >= end_s and all(s.bus_up.values())), None)
    if up_again is None or up_again - end_s > MAX_REOPEN_BACKOFF_S + DT_S + 1e-9:
        problems.append(f"buses up again at {up_again} s: more than the {MAX_REOPEN_BACKOFF_S} s back-off "
                        f"after {end_s} s")
    refused = sum(e.tx_errors for e in rig.endpoints().values())
    reopens = sum(b.reopens for b in rig.buses.values())
    attempts = sum(_injected(rig, "gone_open").values())
    text = (f"{refused} sends refused, {attempts} reopen attempts refused, {reopens} reopens, buses up "
            f"{(up_again or float('nan')) - end_s:.2f} s after the bus came back")
    return problems, text, refused


SCENARIOS: dict[str, tuple[str, str, str, str, CanScenario]] = {
    "can_drop_1_percent": (
        "1 % of the frames every endpoint receives are lost, for 3 s",
        "a lost tick or setpoint part is counted (out_of_order, incomplete) at the next tick, a lost telemetry "
        "part at the next sample; within 0.1 s of the first loss",
        "vehicles apply only whole ticks and stay ARMED (a failsafe needs 5 ticks lost in a row); the load "
        "keeps every vehicle online",
        "nothing to recover: the next whole tick is applied",
        CanScenario(_everywhere(FaultKind.DROP, probability=0.01), 3.0, 0.1, RECOVERY_BOUND_S, "frame", "never",
                    _drops)),
    "can_drop_10_percent": (
        "10 % of the frames every endpoint receives are lost, for 3 s",
        "counted (out_of_order, incomplete) at the next tick or telemetry sample; within 0.1 s of the first loss",
        "vehicles apply only whole ticks; after 50 ms without one a vehicle holds its level failsafe; "
        "3 heartbeats lost in a row take a vehicle offline at the load",
        f"ARMED after {RECOVERY_TICKS} consecutive whole ticks, online at the next heartbeat (0.21 s)",
        CanScenario(_everywhere(FaultKind.DROP, probability=0.10), 3.0, 0.1, RECOVERY_BOUND_S, "frame", "allowed",
                    _drops)),
    "can_duplicate": (
        "5 % of the received frames arrive twice, for 3 s",
        "every copy on a stream the receiver checks is counted duplicate in the same poll (0 s)",
        "the copy is never applied; vehicles stay ARMED",
        "nothing to recover",
        CanScenario(_everywhere(FaultKind.DUPLICATE, probability=0.05), 3.0, DT_S, RECOVERY_BOUND_S, "stream",
                    "never", _duplicates)),
    "can_reorder": (
        "in 20 % of the polls up to 8 received frames arrive shuffled, for 3 s",
        "a vehicle counts a setpoint part ahead of its tick out_of_order (the tick incomplete), a part behind "
        "the next tick stale, in the same poll (0 s); the load takes telemetry parts in any order",
        "only whole, in-order ticks are applied; a vehicle may hold its failsafe after 50 ms without one",
        f"ARMED after {RECOVERY_TICKS} consecutive whole ticks (0.21 s)",
        CanScenario(_everywhere(FaultKind.REORDER, probability=0.2, window=8), 3.0, DT_S, RECOVERY_BOUND_S, "swap",
                    "allowed", _reorders, unaffected=("load",))),
    "can_bitflip": (
        "2 % of the received frames get 1 to 3 flipped data bits, for 3 s",
        "CRC-8 mismatch: every flipped frame is counted corrupt in the same poll (0 s)",
        "a corrupt frame is never applied; its tick is incomplete; a vehicle may hold its failsafe after 50 ms",
        f"ARMED after {RECOVERY_TICKS} consecutive whole ticks (0.21 s)",
        CanScenario(_everywhere(FaultKind.BITFLIP, probability=0.02), 3.0, DT_S, RECOVERY_BOUND_S, "all",
                    "allowed", _bitflips)),
    "can_garbage_burst": (
        "100 ms of random frames (id, length, bytes) at 5000 frames/s into every endpoint",
        "counted unknown_id, wrong_length, corrupt or out_of_range in the same poll (0 s)",
        "no garbage frame is applied; the legitimate frames in between still are; vehicles stay ARMED",
        "nothing to recover",
        CanScenario(_everywhere(FaultKind.GARBAGE, rate_hz=5000.0), 0.1, DT_S, RECOVERY_BOUND_S, "all", "never",
                    _garbage)),
    "can_send_errors": (
        "every send of every endpoint raises CanOperationError (ENETDOWN) for 0.5 s",
        "each refused frame is counted in tx_errors at once (0 s); vehicles see no setpoint and the load no "
        "heartbeat",
        "no exception escapes; vehicles hold the level failsafe within 50 ms; the load marks them offline "
        "after 3 missed heartbeats",
        f"ARMED after {RECOVERY_TICKS} consecutive ticks, online at the next heartbeat (0.21 s)",
        CanScenario(_everywhere(FaultKind.SEND_ERROR), 0.5, DT_S, RECOVERY_BOUND_S, "all", "expected",
                    _tx_refusals("send_refused"))),
    "can_buffer_full": (
        "the load's transmit queue stops draining for 0.5 s: 10 frames queue, then ENOBUFS",
        "the first refused frame is counted in tx_errors (within 2 ticks of the stall)",
        "no exception escapes; vehicles hold the level failsafe within 50 ms; the 10 queued frames "
        "arrive late and are never applied in ARMED",
        f"ARMED after {RECOVERY_TICKS} consecutive ticks (0.21 s)",
        CanScenario(lambda start, end: {"load": (CanFault(FaultKind.BUFFER_FULL, start, end),)}, 0.5, 2 * DT_S,
                    RECOVERY_BOUND_S, "all", "expected", _tx_refusals("buffer_full"))),
    "can_bus_gone": (
        "the bus goes away for 1 s: send, receive and open raise ENODEV on every endpoint",
        "the first failed receive marks the bus down (same poll, 0 s); sends while down count as tx_errors",
        "no exception escapes; the bus is closed and reopened with back-off 0.1 s doubling to 1 s; vehicles "
        "hold the failsafe, the load marks them offline",
        f"bus reopened within {MAX_REOPEN_BACKOFF_S} s of its return, then ARMED and online (1.21 s)",
        CanScenario(_everywhere(FaultKind.GONE), 1.0, DT_S, MAX_REOPEN_BACKOFF_S + RECOVERY_BOUND_S, "all",
                    "expected", _gone)),
}


def _row(name: str):
    def run(ctx: FaultContext) -> FaultResult:
        return run_scenario(name, SCENARIOS[name][4], ctx)
    return run


def _fuzz_row(ctx: FaultContext) -> FaultResult:
    report = run_fuzz(ctx.seed, FUZZ_BATCHES)
    (ctx.out_dir / "fuzz.txt").write_text(report.text() + "\n")
    print(f"[faults] can_fuzz: {report.frames} frames into both receivers", file=sys.stderr, flush=True)
    held = not report.violations and report.frames >= 100_000 and report.every_outcome_seen
    return FaultResult(name="can_fuzz", category="can", injected=report.frames > 0, detected=report.hostile_counted,
                       detection_time_s=0.0, behaviour_held=held, recovered=report.recovered == report.batches,
                       lost=report.rejected, detail=report.summary(), seed=ctx.seed)


CASES: tuple[FaultCase, ...] = tuple(
    FaultCase(name=name, category="can", fault=fault, detection=detection, reaction=reaction, recovery=recovery,
              test=f"{TEST}::test_can_row[{name}]", run=_row(name))
    for name, (fault, detection, reaction, recovery, _) in SCENARIOS.items()) + (
    FaultCase(name="can_fuzz", category="can",
              fault=f"{FUZZ_BATCHES} batches of 480 random, bit-flipped, truncated, replayed and re-flagged frames "
                    "mixed with legitimate traffic, into a vehicle endpoint and the load link (>= 100 000 frames)",
              detection="every frame gets exactly one outcome at once; every bit-flipped frame is corrupt",
              reaction="no exception; whatever is applied is valid (unit quaternion, thrust within T_m, rates in "
                       "range); every outcome occurs",
              recovery="after each batch a clean stream is accepted and applied again",
              test=f"{TEST}::test_can_fuzz_row", run=_fuzz_row),)

"""Fault rows of the node graph: nodes that stop or restart, a vehicle whose link goes silent, the operator.

Each row's injection lives in its own module (``hil_node``, ``hil_link``, ``hil_operator``); this module states
the promises. The bounds quoted here are the constants the injections judge against.
"""
from __future__ import annotations

from mavts_bringup.faults import hil_operator
from mavts_bringup.faults.model import FaultCase, FaultContext, FaultResult


def _operator(ctx: FaultContext) -> FaultResult:
    return hil_operator.run(ctx)


CASES: tuple[FaultCase, ...] = (
    FaultCase(
        name=hil_operator.NAME, category="operator",
        fault="goals that are NaN, inside an obstacle, outside the tilt band or workspace, not a rotation, in "
              "the wrong frame; FLIGHT -> TAKEOFF, FLIGHT -> IDLE, an unknown mode; "
              f"{hil_operator.FLOOD_COUNT} bad goals in {hil_operator.FLOOD_S:g} s",
        detection=f"each refused on decision/events with its reason within {hil_operator.VERDICT_BOUND_S:g} s",
        reaction="reference stays FLIGHT on the last valid goal and sequence; it keeps its rate (no gap over "
                 f"{hil_operator.REFERENCE_GAP_BOUND_S:g} s); goal queue KEEP_LAST 5, memory growth under "
                 f"{hil_operator.RSS_GROWTH_BOUND_KIB // 1024} MiB",
        recovery="the next valid goal is accepted and becomes the reference",
        test="test/test_faults_operator.py::test_bad_operator_input_is_refused_and_the_reference_holds",
        run=_operator, where="hil"),
)

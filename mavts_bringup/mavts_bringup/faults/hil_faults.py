"""Fault rows of the node graph: nodes that stop or restart, a vehicle whose link goes silent, the operator.

Each row's injection lives in its own module (``hil_node``, ``hil_restart``, ``hil_link``, ``hil_operator``); this module states
the promises. The bounds quoted here are the constants the injections judge against.
"""
from __future__ import annotations

from mavts_bringup.faults import hil_link, hil_node, hil_operator, hil_restart
from mavts_bringup.faults.model import FaultCase

CASES: tuple[FaultCase, ...] = (
    FaultCase(
        name=hil_node.NAME, category="node",
        fault="the controller stops publishing: frozen (SIGSTOP) for 0.2 s, for 1 s, then for good, in a hover",
        detection=f"every vehicle FAILSAFE on the bus and swarmlink/link_health setpoints_stale within "
                  f"{hil_node.DETECTION_BOUND_S:.2f} s (50 ms setpoint timeout + one telemetry period + 50 ms)",
        reaction=f"vehicles level at their hover share, holding height for {hil_node.FAILSAFE_HOLD_S:g} s "
                 f"(within {hil_node.HOLD_BAND_M:g} m), then a level descent at "
                 f"{hil_node.FAILSAFE_DESCENT_RATE_M_S:g} ± {hil_node.RATE_BAND_M_S:g} m/s, each vehicle on its own "
                 "height profile and vertical velocity; tilt stays in the band",
        recovery=f"re-engaged only after {hil_node.RECOVERY_TICKS} valid ticks, within "
                 f"{hil_node.REENGAGE_BOUND_S:g} s of SIGCONT; for good: touchdown at the descent rate, motors "
                 "off once landed",
        test="test/test_faults_hil.py::test_controller_stops_failsafe_recovery_and_descent",
        run=hil_node.run, where="hil"),
    FaultCase(
        name=hil_restart.NAME, category="node",
        fault="the controller is killed (SIGKILL) in a hover and respawned at once",
        detection=f"every vehicle FAILSAFE on the bus within {hil_node.DETECTION_BOUND_S:.2f} s; setpoints_stale "
                  "on swarmlink/link_health",
        reaction="the vehicles' failsafe (level, hover share, hold then descent) bridges the restart; no "
                 f"vehicle's commanded thrust changes by more than {hil_restart.THRUST_JUMP_BOUND_N:.2f} N "
                 "(T_m / 4) from one command to the next while the load is airborne (in the air before and "
                 "after), the hand-back included (a change across a stall of the simulated flight "
                 f"controllers, commands over {hil_restart.COMMAND_GAP_S:g} s apart, is reported with the stall); "
                 "the restarted controller sends nothing before its first reference (no motors-off setpoint "
                 "with the load airborne)",
        recovery="the restarted controller starts its nominal from the measured state (first nominal within "
                 f"{hil_restart.NOMINAL_START_BOUND_M:g} m of it) and says so in controller/status "
                 "(nominal_initialised); the vehicles re-engage, and the first nominal after they do starts "
                 f"within {hil_restart.NOMINAL_START_BOUND_M:g} m of the load; the load is back at the goal",
        test="test/test_faults_hil.py::test_a_restarted_controller_starts_from_the_measured_state",
        run=hil_restart.run, where="hil"),
    FaultCase(
        name=hil_restart.SWARMLINK_NAME, category="node",
        fault="the Swarmlink node is killed (SIGKILL) in a hover and respawned at once (swarmlink and "
              "vehicle_bridge in two processes, over vcan0 where it exists, else over mavts_tcp, the loopback "
              "TCP CAN bus)",
        detection=f"every vehicle FAILSAFE on the bus within {hil_node.DETECTION_BOUND_S:.2f} s (no setpoint "
                  "frames)",
        reaction="the vehicles' failsafe bridges the restart; no vehicle's commanded thrust changes by more "
                 f"than {hil_restart.THRUST_JUMP_BOUND_N:.2f} N (T_m / 4) from one command to the next while "
                 "the load is airborne (stalls as above)",
        recovery="the restarted node re-arms the vehicles from the reference; they re-engage after the "
                 f"recovery ticks, and the first nominal after they do starts within "
                 f"{hil_restart.NOMINAL_START_BOUND_M:g} m of the load; the load is back at the goal",
        test="test/test_faults_hil.py::test_a_restarted_swarmlink_node_is_bridged_by_the_failsafe",
        run=hil_restart.run_swarmlink, where="hil"),
    FaultCase(
        name=hil_link.NAME, category="link",
        fault=f"vehicle {hil_link.SILENT_VEHICLE}'s telemetry and heartbeats stop (the simulated vehicle's CAN "
              "transmitter silenced through the vehicle bridge's silent_vehicle_ids) in a hover",
        detection=f"marked offline on swarmlink/link_health within {hil_link.DETECTION_BOUND_S:.2f} s (3 missed "
                  "heartbeats + one poll + 50 ms); the other vehicles stay online",
        reaction=f"decision/events reports it; reference HOLD where the load is within "
                 f"{hil_link.REACTION_BOUND_S:g} s, LANDING there {hil_link.OFFLINE_HOLD_S:g} s later "
                 f"(± {hil_link.LANDING_BAND_S:g} s); no TAKEOFF or FLIGHT while it is offline",
        recovery=f"landed (IDLE) within {hil_link.LANDED_HORIZONTAL_M:g} m of the hold; the transmitter back, the "
                 f"vehicle is online again within {hil_link.BACK_ONLINE_BOUND_S:.2f} s",
        test="test/test_faults_hil.py::test_a_silent_vehicle_is_marked_offline_and_the_load_lands",
        run=hil_link.run, where="hil"),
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
        run=hil_operator.run, where="hil"),
)

"""The operator row: bad goals, forbidden mode switches and a flood of goals against the decision node.

The decision node runs as its own process; the harness is the rest of its world: a stand-in publishes the
load state (on the ground, then at the take-off pose), a client calls ``set_mode`` and publishes goals. The
load is brought to FLIGHT on a valid goal A; then every bad input is sent one at a time and its verdict read
from ``decision/events`` (detection time = send -> REFUSED event); then 1000 bad goals in one second. The
row holds when every bad input is refused with its reason, ``reference`` keeps its rate, mode FLIGHT, goal A
and goal sequence throughout, the node's memory does not grow with the flood (its goal queue is KEEP_LAST 5),
and a valid goal B afterwards is accepted and becomes the reference (recovery).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from geometry_msgs.msg import PoseStamped
from mavts_controller.nodes.node_params import COMMAND_QOS, CONTROL_QOS, OPERATOR_QOS
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from mavts_bringup.faults.hil_support import (child_env, client_node, conclude, executable, node_process,
                                              rss_kib, spin_for, spin_until)
from mavts_bringup.faults.model import FaultContext, FaultResult
from mavts_bringup.node_processes import claim_domain_id
from mavts_msgs.msg import FlightMode, LoadReference, LoadState
from mavts_msgs.srv import SetMode

NAME = "operator_bad_goals_modes_flood"
NAMESPACE = "/faults_operator"
OBSTACLE = (2.0, 0.0, -2.0, 0.5)          # x, y, z, radius [m; {E}]
TILT_BAND = (0.95, 1.0)
TAKEOFF_HEIGHT_M = 2.0
GOAL_A = (0.5, 0.0, -2.0)                 # valid: level, 1.0 m from the obstacle surface
GOAL_B = (-0.5, 0.5, -2.5)
STATE_RATE_HZ = 50.0
FLOOD_COUNT = 1000
FLOOD_S = 1.0
VERDICT_BOUND_S = 0.5
"""A bad input is refused (its REFUSED event published) within this [s]."""
REFERENCE_GAP_BOUND_S = 0.5
"""``reference`` (10 Hz) never pauses longer than this during the flood [s]."""
RSS_GROWTH_BOUND_KIB = 10 * 1024
"""The decision process grows by less than this over the flood [KiB]."""
STARTUP_TIMEOUT_S = 30.0
EVENT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=FLOOD_COUNT, reliability=ReliabilityPolicy.RELIABLE)


def _goal(position: tuple[float, float, float], q_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
          frame: str = "world") -> PoseStamped:
    message = PoseStamped()
    message.header.frame_id = frame
    message.pose.position.x, message.pose.position.y, message.pose.position.z = position
    o = message.pose.orientation
    o.w, o.x, o.y, o.z = q_wxyz
    return message


TILTED = (math.cos(0.25), math.sin(0.25), 0.0, 0.0)  # 0.5 rad about x: e3'Re3 = cos 0.5 = 0.878 < 0.95
BAD_GOALS: tuple[tuple[str, PoseStamped, str], ...] = (
    ("nan_position", _goal((float("nan"), 0.0, -2.0)), "finite"),
    ("inside_obstacle", _goal((2.0, 0.0, -2.2)), "obstacles[0]"),
    ("outside_tilt_band", _goal(GOAL_A, TILTED), "tilt band"),
    ("outside_workspace", _goal((50.0, 0.0, -2.0)), "workspace"),
    ("not_a_rotation", _goal(GOAL_A, (0.0, 0.0, 0.0, 0.0)), "orientation"),
    ("wrong_frame", _goal(GOAL_A, frame="map"), "frame_id"),
)
BAD_MODES: tuple[tuple[str, int, str], ...] = (
    ("flight_to_takeoff", FlightMode.TAKEOFF, "FLIGHT -> TAKEOFF is not allowed"),
    ("flight_to_idle", FlightMode.IDLE, "FLIGHT -> IDLE is not allowed"),
    ("unknown_mode", 42, "unknown mode 42"),
)


@dataclass
class Observed:
    """What the harness saw on the decision node's topics (receive times: time.monotonic)."""

    references: list[tuple[float, LoadReference]] = field(default_factory=list)
    events: list[tuple[float, str]] = field(default_factory=list)
    load_z_m: float = 0.0

    def last_reference(self) -> LoadReference | None:
        return self.references[-1][1] if self.references else None


def _at(reference: LoadReference | None, position: tuple[float, float, float], mode: int) -> bool:
    if reference is None or reference.mode.mode != mode:
        return False
    p = reference.target_pose.position
    return max(abs(p.x - position[0]), abs(p.y - position[1]), abs(p.z - position[2])) < 1e-9


def run(ctx: FaultContext) -> FaultResult:
    domain = claim_domain_id()
    env = child_env(domain)
    command = [executable("mavts_controller", "decision", env), "--ros-args", "-r", f"__ns:={NAMESPACE}",
               "-p", f"obstacles:=[{', '.join(str(v) for v in OBSTACLE)}]",
               "-p", f"tilt_cos_min:={TILT_BAND[0]}", "-p", f"tilt_cos_max:={TILT_BAND[1]}",
               "-p", f"takeoff_height_m:={TAKEOFF_HEIGHT_M}"]
    seen = Observed()
    record: dict = {"bounds": {"verdict_s": VERDICT_BOUND_S, "reference_gap_s": REFERENCE_GAP_BOUND_S,
                               "rss_growth_kib": RSS_GROWTH_BOUND_KIB}, "inputs": {}}
    failures: list[str] = []
    with node_process(command, env, ctx.out_dir / "decision.log") as process, \
            client_node("faults_operator", domain) as (node, executor):
        node.create_subscription(LoadReference, f"{NAMESPACE}/reference",
                                 lambda m: seen.references.append((time.monotonic(), m)), COMMAND_QOS)
        node.create_subscription(String, f"{NAMESPACE}/decision/events",
                                 lambda m: seen.events.append((time.monotonic(), m.data)), EVENT_QOS)
        state_pub = node.create_publisher(LoadState, f"{NAMESPACE}/load/state", CONTROL_QOS)
        goal_pub = node.create_publisher(PoseStamped, f"{NAMESPACE}/goal_pose", OPERATOR_QOS)
        client = node.create_client(SetMode, f"{NAMESPACE}/set_mode")
        next_state_s = [0.0]

        def stand_in() -> None:  # the plant's load/state, at rest at the stand-in height
            now = time.monotonic()
            if now >= next_state_s[0]:
                next_state_s[0] = now + 1.0 / STATE_RATE_HZ
                state = LoadState()
                state.header.frame_id = "world"
                state.header.stamp = node.get_clock().now().to_msg()
                state.pose.position.z = seen.load_z_m
                state.pose.orientation.w = 1.0
                state_pub.publish(state)

        def wait(done, timeout_s: float) -> bool:
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                stand_in()
                if done():
                    return True
                executor.spin_once(timeout_sec=0.005)
            return done()

        def set_mode(mode: int) -> SetMode.Response:
            future = client.call_async(SetMode.Request(mode=FlightMode(mode=int(mode))))
            if not wait(future.done, STARTUP_TIMEOUT_S):
                raise RuntimeError(f"set_mode {mode}: no answer within {STARTUP_TIMEOUT_S} s")
            return future.result()

        def verdict(send, expected: str) -> tuple[float | None, str]:
            """Send one input; (send -> REFUSED event [s], the event) or (None, what came instead)."""
            before = len(seen.events)
            sent_s = time.monotonic()
            send()
            wait(lambda: len(seen.events) > before, VERDICT_BOUND_S * 4)
            if len(seen.events) == before:
                return None, "no event"
            at_s, text = seen.events[before]
            ok = "REFUSED" in text and expected in text
            return (at_s - sent_s if ok else None), text

        if not spin_until(executor, client.service_is_ready, STARTUP_TIMEOUT_S):
            raise RuntimeError(f"the decision node did not come up:\n{(ctx.out_dir / 'decision.log').read_text()}")
        if not wait(lambda: seen.last_reference() is not None, STARTUP_TIMEOUT_S):
            raise RuntimeError("no reference from the decision node")
        if not set_mode(FlightMode.TAKEOFF).success:
            raise RuntimeError("TAKEOFF refused on the ground")
        seen.load_z_m = -TAKEOFF_HEIGHT_M  # the stand-in arrives at the take-off pose: TAKEOFF -> HOLD
        if not wait(lambda: seen.last_reference() is not None and seen.last_reference().mode.mode == FlightMode.HOLD,
                    STARTUP_TIMEOUT_S):
            raise RuntimeError("no automatic TAKEOFF -> HOLD at the take-off pose")
        goal_pub.publish(_goal(GOAL_A))
        if not wait(lambda: any("accepted" in text for _, text in seen.events if text.startswith("goal_pose")),
                    STARTUP_TIMEOUT_S) or not set_mode(FlightMode.FLIGHT).success:
            raise RuntimeError("valid goal A or FLIGHT refused")
        if not wait(lambda: _at(seen.last_reference(), GOAL_A, FlightMode.FLIGHT), STARTUP_TIMEOUT_S):
            raise RuntimeError("reference does not fly to goal A")
        sequence_a = seen.last_reference().sequence
        injected_s = time.monotonic()

        # One bad input at a time: each refused with its reason, within the bound.
        latencies = []
        for name, message, expected in BAD_GOALS:
            latency, text = verdict(lambda m=message: goal_pub.publish(m), expected)
            record["inputs"][name] = {"verdict_s": latency, "event": text}
            latencies.append(latency)
        for name, mode, expected in BAD_MODES:
            future_holder = {}

            def request(mode: int = mode) -> None:
                future_holder["f"] = client.call_async(SetMode.Request(mode=FlightMode(mode=int(mode))))
            latency, text = verdict(request, expected)
            wait(lambda: future_holder["f"].done(), VERDICT_BOUND_S * 4)
            response = future_holder["f"].result() if future_holder["f"].done() else None
            if response is None or response.success or expected not in response.reason:
                latency = None
            record["inputs"][name] = {"verdict_s": latency, "event": text,
                                      "response": response.reason if response is not None else None}
            latencies.append(latency)
        for (name, entry) in record["inputs"].items():
            if entry["verdict_s"] is None or entry["verdict_s"] > VERDICT_BOUND_S:
                failures.append(f"{name}: {entry['event']}")

        # The flood: FLOOD_COUNT bad goals within FLOOD_S, the stand-in state going on.
        bad = [message for _, message, _ in BAD_GOALS[:4]]
        rss_before = rss_kib(process.pid)
        events_before, refs_before = len(seen.events), len(seen.references)
        flood_start = time.monotonic()
        for index in range(FLOOD_COUNT):
            while time.monotonic() < flood_start + FLOOD_S * index / FLOOD_COUNT:
                stand_in()
                executor.spin_once(timeout_sec=0.0)
            goal_pub.publish(bad[index % len(bad)])
        flood_end = time.monotonic()
        spin_for(executor, 2.0, stand_in)  # the node works off what it kept
        rss_after = rss_kib(process.pid)
        flood_events = [text for _, text in seen.events[events_before:]]
        flood_refs = [t for t, _ in seen.references[refs_before:]]
        gaps = [b - a for a, b in zip([flood_start] + flood_refs, flood_refs + [time.monotonic()])]
        last_flood_event_s = max((t for t, _ in seen.events[events_before:]), default=flood_end)
        record["flood"] = {
            "sent": FLOOD_COUNT, "seconds": flood_end - flood_start,
            "refused_events": sum("REFUSED" in t for t in flood_events),
            "accepted_events": sum("accepted" in t for t in flood_events),
            "max_reference_gap_s": max(gaps), "rss_before_kib": rss_before, "rss_after_kib": rss_after,
            "backlog_s": last_flood_event_s - flood_end}
        flood = record["flood"]
        held_on_a = all(_at(m, GOAL_A, FlightMode.FLIGHT) and m.sequence == sequence_a
                        for t, m in seen.references if t >= injected_s)
        if not held_on_a:
            failures.append("reference left FLIGHT / goal A during the bad inputs")
        if flood["accepted_events"] or not flood["refused_events"]:
            failures.append(f"flood: {flood['refused_events']} refused, {flood['accepted_events']} accepted")
        if flood["max_reference_gap_s"] > REFERENCE_GAP_BOUND_S:
            failures.append(f"reference paused {flood['max_reference_gap_s']:.3f} s")
        if rss_after - rss_before > RSS_GROWTH_BOUND_KIB:
            failures.append(f"decision grew {rss_after - rss_before} KiB over the flood")
        alive = process.poll() is None

        # Recovery: a valid goal B is accepted and becomes the reference.
        recovery_start = time.monotonic()
        goal_pub.publish(_goal(GOAL_B))
        recovered = alive and wait(lambda: _at(seen.last_reference(), GOAL_B, FlightMode.FLIGHT)
                                   and seen.last_reference().sequence == sequence_a + 1, STARTUP_TIMEOUT_S)
        record["recovery_s"] = time.monotonic() - recovery_start if recovered else None
    detected = all(v is not None for v in latencies) and flood["refused_events"] > 0
    detection = max(v for v in latencies if v is not None) if any(v is not None for v in latencies) else None
    record.update(detection_time_s=detection, alive=alive)
    detail = conclude(ctx.out_dir, record, failures, f"{len(latencies)} bad inputs refused with reasons (slowest {detection or float('nan'):.3f} s); "
              f"flood {FLOOD_COUNT} in {flood['seconds']:.2f} s: {flood['refused_events']} refusals published, "
              f"0 accepted, reference gap <= {flood['max_reference_gap_s']:.2f} s, "
              f"RSS +{(rss_after - rss_before) / 1024:.1f} MiB; goal B after {record['recovery_s'] or float('nan'):.2f} s")
    return FaultResult(name=NAME, category="operator", injected=True, detected=detected,
                       detection_time_s=detection, behaviour_held=not failures and alive, recovered=recovered,
                       lost=FLOOD_COUNT - flood["refused_events"], seed=ctx.seed, detail=detail)

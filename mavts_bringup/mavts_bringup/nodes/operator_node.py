"""The *operator* node: the scripted pilot of a HIL run (take off, fly to the goal, land).

Steps, each with its own time limit (parameters):

1. wait for the graph: the decision's ``set_mode`` service, a ``load/state``
   sample, a ``reference``, a ``controller/status`` and every vehicle online
   in ``swarmlink/link_health``;
2. request TAKEOFF; wait for the decision's automatic TAKEOFF -> HOLD (no goal yet);
3. publish the goal on ``goal_pose`` (PoseStamped, frame ``world``) and wait
   for the decision to accept it (``decision/events``), then request FLIGHT;
4. wait until the load holds the goal within the tolerances for ``settle_s``
   (or ``flight_timeout_s`` passes: then it lands anyway and fails);
5. request LANDING; wait for the automatic LANDING -> IDLE; exit 0.

A step that times out or a refused request ends the node with exit code 1
and the reason in its log; so does a load farther than ``abort_distance_m``
from both its start and the goal (diverged: landing would be pointless).
Once a second it logs a ``status:`` line (phase, mode, position error, solve
time, link health) that ``scripts/mavts hil`` shows as its progress line.
"""
from __future__ import annotations

import enum
import sys
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from mavts_controller.nodes.node_params import (COMMAND_QOS, CONTROL_QOS, DIAGNOSTIC_QOS, OPERATOR_QOS, ParameterError,
                                                ParamSpec, declare_parameters, let_callbacks_finish_on_ctrl_c,
                                                spin_until_stopped)
from mavts_controller.so3 import exp_so3, log_so3, quaternion_from_rotation, rotation_from_quaternion
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from std_msgs.msg import String

from mavts_msgs.msg import ControllerStatus, FlightMode, LinkHealthArray, LoadReference, LoadState
from mavts_msgs.srv import SetMode

EXIT_OK = 0
EXIT_STEP_FAILED = 1
EXIT_BAD_PARAMETER = 2
STEP_PERIOD_S = 0.05
MODE_NAMES = {FlightMode.IDLE: "IDLE", FlightMode.TAKEOFF: "TAKEOFF", FlightMode.FLIGHT: "FLIGHT",
              FlightMode.HOLD: "HOLD", FlightMode.LANDING: "LANDING"}

PARAMETERS = (
    ParamSpec("goal_position_m", [0.0, 0.0, 0.0], "m, {E} z down", "goal of the system COM", -1e4, 1e4),
    ParamSpec("goal_rotation_vector_rad", [-0.4243, -0.4243, 0.0], "rad", "goal load attitude R0d = exp(r^)",
              -3.1416, 3.1416),
    ParamSpec("position_tolerance_m", 0.15, "m", "goal reached: ||p0 - p_goal|| (c1 of Problem 1)", 0.001, 10.0),
    ParamSpec("attitude_tolerance_rad", 0.1, "rad", "goal reached: ||log(R_goal' R0)|| (c2)", 0.001, 3.14),
    ParamSpec("settle_s", 2.0, "s", "time the goal must be held within the tolerances", 0.0, 600.0),
    ParamSpec("graph_timeout_s", 300.0, "s", "limit for the graph to come up (first NMPC build compiles)", 1.0,
              3600.0),
    ParamSpec("takeoff_timeout_s", 60.0, "s", "limit for TAKEOFF -> HOLD", 1.0, 3600.0),
    ParamSpec("flight_timeout_s", 30.0, "s", "limit for reaching and holding the goal", 1.0, 3600.0),
    ParamSpec("landing_timeout_s", 60.0, "s", "limit for LANDING -> IDLE", 1.0, 3600.0),
    ParamSpec("request_timeout_s", 10.0, "s", "limit for a set_mode answer or a goal verdict", 0.5, 600.0),
    ParamSpec("status_period_s", 1.0, "s", "period of the status log line", 0.1, 60.0),
    ParamSpec("abort_distance_m", 20.0, "m", "airborne farther than this from both start and goal: diverged, abort",
              0.1, 1e4),
)


class Phase(enum.Enum):
    WAIT_GRAPH = "wait_graph"
    TAKEOFF = "takeoff"
    GOAL = "goal"
    FLIGHT = "flight"
    LANDING = "landing"
    DONE = "done"


class OperatorNode(Node):
    def __init__(self) -> None:
        super().__init__("operator")
        v = self._values = declare_parameters(self, PARAMETERS)
        if len(v["goal_position_m"]) != 3 or len(v["goal_rotation_vector_rad"]) != 3:
            raise ParameterError("parameters 'goal_position_m' and 'goal_rotation_vector_rad' need 3 entries")
        self._goal_p = np.asarray(v["goal_position_m"], dtype=float)
        self._goal_R = exp_so3(np.asarray(v["goal_rotation_vector_rad"], dtype=float))
        self.done: Future = Future()
        self.exit_code = EXIT_OK
        self._failure: str | None = None
        self._phase = Phase.WAIT_GRAPH
        self._phase_start_s = time.monotonic()
        self._pending: Future | None = None
        self._pending_since_s = 0.0
        self._goal_verdict: str | None = None
        self._goal_sent = False
        self._within_since_s: float | None = None
        self._state_cdr: bytes | None = None  # latest load/state, serialized
        self._state_cached: tuple[bytes, LoadState] | None = None
        self._start_p: np.ndarray | None = None
        self._mode: int | None = None
        self._status: ControllerStatus | None = None
        self._link: LinkHealthArray | None = None
        self._goal_pub = self.create_publisher(PoseStamped, "goal_pose", OPERATOR_QOS)
        self._client = self.create_client(SetMode, "set_mode")
        # Raw: 100 Hz of load states are only looked at by the 20 Hz step, so decode lazily there.
        self.create_subscription(LoadState, "load/state", self._on_state, CONTROL_QOS, raw=True)
        self.create_subscription(LoadReference, "reference", self._on_reference, COMMAND_QOS)
        self.create_subscription(ControllerStatus, "controller/status", self._on_status, DIAGNOSTIC_QOS)
        self.create_subscription(LinkHealthArray, "swarmlink/link_health", self._on_link, DIAGNOSTIC_QOS)
        self.create_subscription(String, "decision/events", self._on_event, DIAGNOSTIC_QOS)
        self.create_timer(STEP_PERIOD_S, self._step)
        self.create_timer(v["status_period_s"], self._log_status)
        self.get_logger().info(f"operator: goal {self._goal_p.tolist()} m, rotation vector "
                               f"{list(v['goal_rotation_vector_rad'])} rad")

    # ------------------------------------------------------------------ inputs
    def _on_state(self, data: bytes) -> None:
        self._state_cdr = data
        if self._start_p is None:
            p = self._state.pose.position
            self._start_p = np.array([p.x, p.y, p.z])

    @property
    def _state(self) -> LoadState | None:
        """The latest load state, decoded once per new sample."""
        if self._state_cdr is None:
            return None
        if self._state_cached is None or self._state_cached[0] is not self._state_cdr:
            self._state_cached = (self._state_cdr, deserialize_message(self._state_cdr, LoadState))
        return self._state_cached[1]

    def _on_reference(self, message: LoadReference) -> None:
        self._mode = int(message.mode.mode)

    def _on_status(self, message: ControllerStatus) -> None:
        self._status = message

    def _on_link(self, message: LinkHealthArray) -> None:
        self._link = message

    def _on_event(self, message: String) -> None:
        if self._goal_sent and self._goal_verdict is None and message.data.startswith("goal_pose"):
            self._goal_verdict = message.data

    # ------------------------------------------------------------------ helpers
    def _vehicles_online(self) -> tuple[int, int]:
        if self._link is None:
            return 0, 0
        vehicles = [n for n in self._link.nodes if n.node_id >= 1]
        return sum(bool(n.online) for n in vehicles), len(vehicles)

    def goal_errors(self) -> tuple[float, float] | None:
        """(||p0 - p_goal|| [m], ||log(R_goal' R0)|| [rad]) of the latest load state."""
        if self._state is None:
            return None
        pose = self._state.pose
        p = np.array([pose.position.x, pose.position.y, pose.position.z])
        q = pose.orientation
        R = rotation_from_quaternion(np.array([q.w, q.x, q.y, q.z]))
        return float(np.linalg.norm(p - self._goal_p)), float(np.linalg.norm(log_so3(self._goal_R.T @ R)))

    def _enter(self, phase: Phase) -> None:
        self.get_logger().info(f"step: {self._phase.value} -> {phase.value}")
        self._phase = phase
        self._phase_start_s = time.monotonic()

    def _elapsed_s(self) -> float:
        return time.monotonic() - self._phase_start_s

    def _request(self, mode: int) -> None:
        self.get_logger().info(f"request: set_mode {MODE_NAMES.get(mode, mode)}")
        self._pending = self._client.call_async(SetMode.Request(mode=FlightMode(mode=mode)))
        self._pending_since_s = time.monotonic()

    def _answer(self) -> bool | None:
        """True/False once the pending set_mode answered (False = refused), None while waiting."""
        if self._pending is None:
            return True
        if not self._pending.done():
            if time.monotonic() - self._pending_since_s > self._values["request_timeout_s"]:
                self._fail("set_mode did not answer within request_timeout_s")
            return None
        response = self._pending.result()
        self._pending = None
        if response is None or not response.success:
            self._fail(f"set_mode refused: {getattr(response, 'reason', 'no response')}")
            return False
        self.get_logger().info(f"answer: {response.reason}")
        return True

    def _fail(self, reason: str, land: bool = False) -> None:
        self._failure = reason
        self.exit_code = EXIT_STEP_FAILED
        self.get_logger().error(f"FAILED in step {self._phase.value}: {reason}")
        if land and self._mode not in (None, FlightMode.IDLE, FlightMode.LANDING):
            self._request(FlightMode.LANDING)
            self._enter(Phase.LANDING)
        else:
            self._finish()

    def _finish(self) -> None:
        self._enter(Phase.DONE)
        if not self.done.done():
            self.done.set_result(self.exit_code)

    def _publish_goal(self) -> None:
        message = PoseStamped()
        message.header.frame_id = "world"
        message.header.stamp = self.get_clock().now().to_msg()
        message.pose.position.x, message.pose.position.y, message.pose.position.z = (float(x) for x in self._goal_p)
        w, x, y, z = (float(c) for c in quaternion_from_rotation(self._goal_R))
        o = message.pose.orientation
        o.w, o.x, o.y, o.z = w, x, y, z
        self._goal_sent = True
        self._goal_verdict = None
        self._goal_pub.publish(message)
        self.get_logger().info("goal published")

    # ------------------------------------------------------------------ the script
    def _step(self) -> None:
        if self._phase == Phase.DONE or self._answer() is not True:
            return
        v, elapsed = self._values, self._elapsed_s()
        if self._phase != Phase.WAIT_GRAPH and self._diverged():
            return
        if self._phase == Phase.WAIT_GRAPH:
            online, total = self._vehicles_online()
            if (self._client.service_is_ready() and self._state is not None and self._mode is not None
                    and self._status is not None and total > 0 and online == total):
                self.get_logger().info(f"graph ready: {online}/{total} vehicles online, mode "
                                       f"{MODE_NAMES.get(self._mode, self._mode)}")
                self._request(FlightMode.TAKEOFF)
                self._enter(Phase.TAKEOFF)
            elif elapsed > v["graph_timeout_s"]:
                self._fail(f"graph not up within graph_timeout_s = {v['graph_timeout_s']} s (set_mode ready: "
                           f"{self._client.service_is_ready()}, load state: {self._state is not None}, "
                           f"reference: {self._mode is not None}, controller status: {self._status is not None}, "
                           f"vehicles online: {online}/{total})")
        elif self._phase == Phase.TAKEOFF:
            if self._mode in (FlightMode.HOLD, FlightMode.FLIGHT):
                self._publish_goal()
                self._enter(Phase.GOAL)
            elif elapsed > v["takeoff_timeout_s"]:
                self._fail(f"take-off pose not reached within takeoff_timeout_s = {v['takeoff_timeout_s']} s",
                           land=True)
        elif self._phase == Phase.GOAL:
            if self._goal_verdict is not None:
                if "accepted" not in self._goal_verdict:
                    self._fail(f"goal refused: {self._goal_verdict}", land=True)
                    return
                if self._mode != FlightMode.FLIGHT:
                    self._request(FlightMode.FLIGHT)
                self._enter(Phase.FLIGHT)
            elif elapsed > v["request_timeout_s"]:
                self._fail("no verdict on the goal within request_timeout_s", land=True)
        elif self._phase == Phase.FLIGHT:
            errors = self.goal_errors()
            within = errors is not None and errors[0] <= v["position_tolerance_m"] and \
                errors[1] <= v["attitude_tolerance_rad"] and self._mode == FlightMode.FLIGHT
            now = time.monotonic()
            self._within_since_s = (self._within_since_s or now) if within else None
            if self._within_since_s is not None and now - self._within_since_s >= v["settle_s"]:
                self.get_logger().info(f"goal reached and held {v['settle_s']} s: errors {errors[0]:.3f} m, "
                                       f"{errors[1]:.3f} rad")
                self._request(FlightMode.LANDING)
                self._enter(Phase.LANDING)
            elif elapsed > v["flight_timeout_s"]:
                self._fail(f"goal not reached within flight_timeout_s = {v['flight_timeout_s']} s "
                           f"(errors {errors})", land=True)
        elif self._phase == Phase.LANDING:
            if self._mode == FlightMode.IDLE:
                self.get_logger().info("landed: IDLE")
                self._finish()
            elif elapsed > v["landing_timeout_s"]:
                self._fail(f"not landed within landing_timeout_s = {v['landing_timeout_s']} s")

    def _diverged(self) -> bool:
        if self._state is None or self._start_p is None:
            return False
        pose = self._state.pose.position
        p = np.array([pose.x, pose.y, pose.z])
        distance = min(np.linalg.norm(p - self._start_p), np.linalg.norm(p - self._goal_p))
        if np.isfinite(distance) and distance <= self._values["abort_distance_m"]:
            return False
        self._fail(f"diverged: the load is at {np.round(p, 2).tolist()} m, {distance:.1f} m from both its start "
                   f"and the goal (abort_distance_m = {self._values['abort_distance_m']})")
        return True

    def _log_status(self) -> None:
        errors = self.goal_errors()
        online, total = self._vehicles_online()
        status = self._status
        solve = "n/a" if status is None else f"{status.solve_time_s * 1e3:.1f} ms"
        fallback = "n/a" if status is None else str(status.fallback)
        self.get_logger().info(
            f"status: phase={self._phase.value} mode={MODE_NAMES.get(self._mode, self._mode)} "
            f"pos_err={'n/a' if errors is None else f'{errors[0]:.3f}'} m "
            f"att_err={'n/a' if errors is None else f'{errors[1]:.3f}'} rad solve={solve} fallback={fallback} "
            f"link={online}/{total}")


def main(args: list[str] | None = None) -> int:
    let_callbacks_finish_on_ctrl_c()
    rclpy.init(args=args)
    try:
        node = OperatorNode()
    except ParameterError as error:
        rclpy.logging.get_logger("operator").fatal(f"bad parameter: {error}")
        rclpy.try_shutdown()
        return EXIT_BAD_PARAMETER
    code = EXIT_STEP_FAILED
    try:
        if spin_until_stopped(lambda: rclpy.spin_until_future_complete(node, node.done), node.get_logger()):
            node.get_logger().warning("interrupted before the script finished")
        code = node.exit_code if node.done.done() else EXIT_STEP_FAILED
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())

"""The *Decision* node (paper 5.3.2, Fig. 23): operator input -> load reference.

Subscribes (relative names, so a namespace works):
  ``load/state``  mavts_msgs/LoadState       measured load (ground pose, auto transitions)
  ``goal_pose``   geometry_msgs/PoseStamped  goal of the system COM + load attitude, frame ``world``
  ``joy``         sensor_msgs/Joy            sticks move the goal (FLIGHT only); buttons take off, land,
                                             hold and stop (:mod:`mavts_controller.joystick_buttons`)
  ``swarmlink/link_health``  mavts_msgs/LinkHealthArray  vehicles offline: HOLD, then LANDING
Serves:
  ``set_mode``    mavts_msgs/srv/SetMode     idle / take-off / flight / hold / landing
Publishes:
  ``reference``        mavts_msgs/LoadReference  at ``publish_rate_hz`` and on every change
  ``decision/events``  std_msgs/String           accepted and refused requests, with reasons

All logic is in :mod:`mavts_controller.decision`; this file only converts.
"""
from __future__ import annotations

import sys

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import Joy
from std_msgs.msg import String

from mavts_controller.decision import DecisionLimits, DecisionLogic, Obstacle, Outcome
from mavts_controller.joystick_buttons import ButtonMap, JoystickButtons
from mavts_controller.nodes.conversions import WORLD_FRAME_ID, array3, load_state_from_msg, reference_to_msg, rotation
from mavts_controller.nodes.mission_params import MISSION_PARAMETERS
from mavts_controller.nodes.node_params import (COMMAND_QOS, CONTROL_QOS, DIAGNOSTIC_QOS, OPERATOR_QOS, ParameterError,
                                                ParamSpec, declare_parameters, run_nodes)
from mavts_msgs.msg import FlightMode as FlightModeMsg
from mavts_msgs.msg import LinkHealthArray
from mavts_msgs.msg import LoadReference as LoadReferenceMsg
from mavts_msgs.msg import LoadState as LoadStateMsg
from mavts_msgs.srv import SetMode

# A joystick gap longer than this is a dropped connection, not a long press.
MAX_JOYSTICK_STEP_S = 0.2

PARAMETERS = MISSION_PARAMETERS + (
    ParamSpec("workspace_min_m", [-20.0, -20.0, -30.0], "m, {E}", "lower corner of the goal box", -1e4, 1e4),
    ParamSpec("workspace_max_m", [20.0, 20.0, 15.0], "m, {E}", "upper corner of the goal box", -1e4, 1e4),
    ParamSpec("obstacle_margin_m", 0.3, "m", "clearance a goal keeps from an obstacle surface (position tube)", 0.0, 100.0),
    ParamSpec("takeoff_height_m", 2.0, "m", "climb of the take-off pose above the ground pose", 0.1, 100.0, runtime=True),
    ParamSpec("vertical_lead_m", 0.5, "m", "take-off/landing reference leads the measured height by at most this",
              0.05, 10.0, runtime=True),
    ParamSpec("position_tolerance_m", 0.15, "m", "pose reached: position error (ends take-off and landing)",
              0.01, 10.0, runtime=True),
    ParamSpec("attitude_tolerance_rad", 0.1, "rad", "pose reached: attitude error", 0.001, 3.14, runtime=True),
    ParamSpec("landed_speed_m_s", 0.1, "m/s", "pose reached: speed", 0.001, 10.0, runtime=True),
    ParamSpec("joystick_max_speed_m_s", 1.0, "m/s", "goal speed at full stick", 0.0, 10.0, runtime=True),
    ParamSpec("joystick_max_yaw_rate_rad_s", 0.5, "rad/s", "goal yaw rate at full stick", 0.0, 5.0, runtime=True),
    ParamSpec("joystick_deadband", 0.05, "1", "stick magnitude ignored around centre", 0.0, 0.99, runtime=True),
    ParamSpec("joystick_axes", [1, 0, 4, 3], "index", "Joy axes driving goal x, y, z, yaw", 0, 64, runtime=True),
    ParamSpec("joystick_axis_signs", [1.0, -1.0, -1.0, -1.0], "1", "sign of each of those axes (z down)",
              -1.0, 1.0, runtime=True),
    ParamSpec("publish_rate_hz", 10.0, "Hz", "reference republish rate", 0.5, 200.0, runtime=True),
    ParamSpec("offline_hold_s", 2.0, "s", "a vehicle offline this long in HOLD: LANDING", 0.0, 600.0, runtime=True),
    ParamSpec("vehicle_yaw_rad", 0.0, "rad", "yaw reference psi of every vehicle (46)", -3.1416, 3.1416),
    ParamSpec("joystick_button_takeoff", 0, "index", "Joy button requesting TAKEOFF (-1: none; A on a gamepad)",
              -1, 64),
    ParamSpec("joystick_button_land", 1, "index", "Joy button requesting LANDING (-1: none; B)", -1, 64),
    ParamSpec("joystick_button_hold", 2, "index", "Joy button requesting HOLD (-1: none; X)", -1, 64),
    ParamSpec("joystick_button_emergency_stop", 6, "index",
              "Joy button: LANDING from any mode, take-off and hold buttons refused until IDLE (-1: none; back)",
              -1, 64),
)


def limits_from_parameters(values: dict) -> DecisionLimits:
    flat = [float(v) for v in values["obstacles"]]
    if flat == [0.0]:
        flat = []
    if len(flat) % 4:
        raise ParameterError(f"parameter 'obstacles' needs groups of 4 numbers [x, y, z, radius], got {len(flat)}")
    obstacles = tuple(Obstacle(center_m=tuple(flat[i:i + 3]), radius_m=flat[i + 3]) for i in range(0, len(flat), 4))
    try:
        return DecisionLimits(
            tilt_cos_band=(values["tilt_cos_min"], values["tilt_cos_max"]),
            workspace_min_m=tuple(values["workspace_min_m"]), workspace_max_m=tuple(values["workspace_max_m"]),
            obstacles=obstacles, obstacle_margin_m=values["obstacle_margin_m"],
            takeoff_height_m=values["takeoff_height_m"], vertical_lead_m=values["vertical_lead_m"],
            position_tolerance_m=values["position_tolerance_m"],
            attitude_tolerance_rad=values["attitude_tolerance_rad"], landed_speed_m_s=values["landed_speed_m_s"],
            joystick_max_speed_m_s=values["joystick_max_speed_m_s"],
            joystick_max_yaw_rate_rad_s=values["joystick_max_yaw_rate_rad_s"],
            joystick_deadband=values["joystick_deadband"], offline_hold_s=values["offline_hold_s"])
    except ValueError as error:
        raise ParameterError(str(error)) from error


def joystick_mapping(values: dict) -> tuple[list[int], np.ndarray]:
    """The Joy axes driving goal x, y, z and yaw, and their signs."""
    axes = [int(a) for a in values["joystick_axes"]]
    signs = np.asarray(values["joystick_axis_signs"], dtype=float)
    if len(axes) != 4 or signs.shape != (4,):
        raise ParameterError("parameters 'joystick_axes' and 'joystick_axis_signs' need 4 entries (x, y, z, yaw)")
    return axes, signs


class DecisionNode(Node):
    def __init__(self) -> None:
        super().__init__("decision")
        self._values = declare_parameters(self, PARAMETERS, apply=self._apply_parameters)
        self._logic = DecisionLogic(limits=limits_from_parameters(self._values))
        self._joystick_axes, self._joystick_signs = joystick_mapping(self._values)
        self._last_joy_time_s: float | None = None
        try:
            self._buttons = JoystickButtons(ButtonMap(
                takeoff=self._values["joystick_button_takeoff"], land=self._values["joystick_button_land"],
                hold=self._values["joystick_button_hold"],
                emergency_stop=self._values["joystick_button_emergency_stop"]))
        except ValueError as error:
            raise ParameterError(str(error)) from error
        self._reference_pub = self.create_publisher(LoadReferenceMsg, "reference", COMMAND_QOS)
        self._events_pub = self.create_publisher(String, "decision/events", DIAGNOSTIC_QOS)
        self.create_subscription(LoadStateMsg, "load/state", self._on_state, CONTROL_QOS)
        self.create_subscription(PoseStamped, "goal_pose", self._on_goal, OPERATOR_QOS)
        self.create_subscription(Joy, "joy", self._on_joy, OPERATOR_QOS)
        self.create_subscription(LinkHealthArray, "swarmlink/link_health", self._on_link_health, DIAGNOSTIC_QOS)
        self.create_service(SetMode, "set_mode", self._on_set_mode)
        self._timer = self.create_timer(1.0 / self._values["publish_rate_hz"], self._on_timer)
        self.get_logger().info(f"decision ready: mode {self._logic.mode.name}, tilt band "
                               f"{self._logic.limits.tilt_cos_band}, {len(self._logic.limits.obstacles)} obstacles")

    def _apply_parameters(self, changes: dict) -> None:
        """Run-time parameter changes: checked together with the values they must agree with, then applied."""
        values = {**self._values, **changes}
        limits = limits_from_parameters(values)
        axes, signs = joystick_mapping(values)
        self._values, self._logic.limits = values, limits
        self._joystick_axes, self._joystick_signs = axes, signs
        if "publish_rate_hz" in changes:
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(1.0 / values["publish_rate_hz"], self._on_timer)

    def _event(self, what: str, outcome: Outcome) -> None:
        text = f"{what}: {'accepted' if outcome.accepted else 'REFUSED'}: {outcome.reason}"
        # rclpy ties a severity to each logging call site, hence two calls.
        if outcome.accepted:
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)
        self._events_pub.publish(String(data=text))

    def _on_state(self, message: LoadStateMsg) -> None:
        try:
            state = load_state_from_msg(message)
        except ValueError as error:
            self.get_logger().warning(f"load/state dropped: {error}", throttle_duration_sec=1.0)
            return
        before = self._logic.mode
        after = self._logic.update_state(state)
        if after != before:
            self._event("mode", Outcome(True, f"{before.name} -> {after.name} (automatic)"))
            self._publish_reference()

    def _on_link_health(self, message: LinkHealthArray) -> None:
        offline = frozenset(int(n.node_id) for n in message.nodes if not n.online)
        if offline != self._logic.offline_vehicles:
            text = f"link: vehicles {sorted(offline)} offline" if offline else "link: every vehicle online"
            self.get_logger().warning(text)
            self._events_pub.publish(String(data=text))
        self._link_transition(offline)

    def _link_transition(self, offline: frozenset[int]) -> None:
        outcome = self._logic.update_link(offline, self.get_clock().now().nanoseconds * 1e-9)
        if outcome is not None:
            self._event("mode", outcome)
            self._publish_reference()

    def _on_goal(self, message: PoseStamped) -> None:
        frame = message.header.frame_id or WORLD_FRAME_ID
        if frame != WORLD_FRAME_ID:
            self._event("goal_pose", Outcome(False, f"header.frame_id '{frame}' is not '{WORLD_FRAME_ID}'"))
            return
        try:
            goal_rotation = rotation(message.pose.orientation, "pose.orientation")
        except ValueError as error:
            self._event("goal_pose", Outcome(False, str(error)))
            return
        outcome = self._logic.set_goal(array3(message.pose.position), goal_rotation)
        self._event("goal_pose", outcome)
        if outcome.accepted:
            self._publish_reference()

    def _on_joy(self, message: Joy) -> None:
        for action in self._buttons.pressed(message.buttons):
            target, reason = self._buttons.request(action, self._logic.mode)
            outcome = Outcome(False, reason) if target is None else self._logic.request_mode(target)
            if target is not None and action == "emergency_stop":
                outcome = Outcome(outcome.accepted, f"{reason}: {outcome.reason}")
            self._event(f"joy {action}", outcome)
            if outcome.accepted:
                self._publish_reference()
        now_s = self.get_clock().now().nanoseconds * 1e-9
        dt_s = 0.0 if self._last_joy_time_s is None else min(now_s - self._last_joy_time_s, MAX_JOYSTICK_STEP_S)
        self._last_joy_time_s = now_s
        if dt_s <= 0.0:
            return
        if max(self._joystick_axes) >= len(message.axes):
            self.get_logger().warning(f"joy has {len(message.axes)} axes; parameter joystick_axes needs "
                                      f"{max(self._joystick_axes) + 1}", throttle_duration_sec=5.0)
            return
        sticks = self._joystick_signs * np.array([message.axes[i] for i in self._joystick_axes], dtype=float)
        outcome = self._logic.joystick(sticks, dt_s)
        if not outcome.accepted and "only in FLIGHT" not in outcome.reason:
            self._event("joy", outcome)

    def _on_set_mode(self, request: SetMode.Request, response: SetMode.Response) -> SetMode.Response:
        outcome = self._logic.request_mode(request.mode.mode)
        self._event(f"set_mode {request.mode.mode}", outcome)
        response.success = outcome.accepted
        response.reason = outcome.reason
        response.mode = FlightModeMsg(mode=int(self._logic.mode))
        if outcome.accepted:
            self._publish_reference()
        return response

    def _on_timer(self) -> None:
        if self._logic.offline_vehicles:  # HOLD -> LANDING comes with time, not with a message
            self._link_transition(self._logic.offline_vehicles)
        self._publish_reference()

    def _publish_reference(self) -> None:
        reference = self._logic.reference()
        if reference is None:
            return
        self._reference_pub.publish(reference_to_msg(
            reference, self._logic.mode, self.get_clock().now().to_msg(), self._logic.goal_sequence,
            self._values["vehicle_yaw_rad"]))


def main(args: list[str] | None = None) -> int:
    return run_nodes([DecisionNode], "decision", args)


if __name__ == "__main__":
    sys.exit(main())

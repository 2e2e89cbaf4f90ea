"""The *Swarmlink* node (paper 5.3.2, Fig. 23): the load computer's end of the CAN bus.

Subscribes ``controller/setpoints`` (mavts_msgs/VehicleSetpointArray): each
message goes on the bus at once as one Swarmlink tick (TICK + two frames per
vehicle). Subscribes ``reference`` (mavts_msgs/LoadReference) for the flight
mode: IDLE disarms the vehicles, any other mode arms them with that mode
(sent on change and every ``command_period_s``). No command goes out before
the first reference: a node restarted in flight must not disarm vehicles that
are airborne (their failsafe holds them); it re-arms them from the reference. Serves
``swarmlink/emergency_stop`` (std_srvs/Trigger). Publishes
``vehicles/telemetry`` (mavts_msgs/VehicleTelemetryArray, when telemetry
arrives), ``swarmlink/link_health`` (mavts_msgs/LinkHealthArray) and, with
``publish_raw_frames``, every frame on ``swarmlink/can_frames``
(mavts_msgs/CanFrame). Link health also goes out at once when a vehicle goes
offline or online and when the controller's setpoints stop (none for longer
than the vehicles' setpoint timeout: ``setpoints_stale``) or resume, so a
listener learns of either within one poll period. ``can_log_path`` writes the traffic with python-can's
writers (``.log`` candump, ``.asc``, ``.blf``). A bus that goes away is
reopened with a bounded back-off (:class:`mavts_swarmlink.bus.ReopeningBus`);
link health's ``bus`` entry says whether it is up, how often it was reopened
and how many frames it refused to send.

The protocol lives in :mod:`mavts_swarmlink.load_link`; this node converts.
"""
from __future__ import annotations

import sys
import time

from builtin_interfaces.msg import Time
from mavts_controller.nodes.node_params import (COMMAND_QOS, CONTROL_QOS, DIAGNOSTIC_QOS, ParameterError, ParamSpec,
                                                declare_parameters, run_nodes)
from rclpy.node import Node
from std_srvs.srv import Trigger

from mavts_msgs.msg import CanFrame, LinkHealthArray, LoadReference, VehicleSetpointArray, VehicleTelemetryArray
from mavts_swarmlink.bus import open_reopening_bus
from mavts_swarmlink.bus_tap import TappedBus
from mavts_swarmlink.frames import Telemetry
from mavts_swarmlink.load_link import LinkConfig, LoadLink
from mavts_swarmlink.nodes.bus_params import BUS_PARAMETERS, bus_config
from mavts_swarmlink.nodes.conversions import can_frame_to_msg, link_health_to_msg, setpoints_from_msg, telemetry_to_msg
from mavts_swarmlink.protocol import SETPOINT_TIMEOUT_S, FlightMode, NodeMode

PARAMETERS = BUS_PARAMETERS + (
    ParamSpec("poll_rate_hz", 100.0, "Hz", "rate of reading telemetry/heartbeats off the bus (setpoints go out at once)",
              10.0, 5000.0),
    ParamSpec("health_rate_hz", 2.0, "Hz", "rate of swarmlink/link_health", 0.1, 100.0),
    ParamSpec("command_period_s", 1.0, "s", "arm/mode command repeat period", 0.05, 10.0),
    ParamSpec("publish_raw_frames", False, "", "publish every frame on swarmlink/can_frames (debugging)"),
)


def seconds_to_ros_time(clock_offset_s: float, t_s: float) -> Time:
    wall_s = t_s + clock_offset_s
    return Time(sec=int(wall_s), nanosec=int((wall_s - int(wall_s)) * 1e9))


class SwarmlinkNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("swarmlink", **kwargs)
        values = declare_parameters(self, PARAMETERS)
        self._channel = values["can_channel"]
        self._raw_pub = self.create_publisher(CanFrame, "swarmlink/can_frames", DIAGNOSTIC_QOS) \
            if values["publish_raw_frames"] else None
        try:
            bus, self._bus_state = open_reopening_bus(bus_config(values), on_change=self._on_bus_change)
            config = LinkConfig(vehicle_ids=tuple(int(v) for v in values["vehicle_ids"]),
                                max_thrust_n=values["max_thrust_n"])
        except (ValueError, OSError) as error:
            raise ParameterError(str(error)) from error
        self._bus = TappedBus(bus, self._on_raw_frame) if self._raw_pub else bus
        now = time.monotonic()
        # Endpoint times are monotonic; ROS stamps are wall time: one offset converts.
        self._clock_offset_s = time.time() - now
        self._link = LoadLink(config, self._bus, start_time_s=now)
        self._link.node_mode = NodeMode.ARMED
        self._arm = False
        self._flight_mode: FlightMode | None = None  # no reference heard yet: command nothing
        self._next_command_s = now
        self._rejected_setpoints = 0
        self._last_setpoints_s: float | None = None
        self._setpoints_stale = False
        self._setpoint_outages = 0
        self._telemetry_pub = self.create_publisher(VehicleTelemetryArray, "vehicles/telemetry", CONTROL_QOS)
        self._health_pub = self.create_publisher(LinkHealthArray, "swarmlink/link_health", DIAGNOSTIC_QOS)
        self.create_subscription(VehicleSetpointArray, "controller/setpoints", self._on_setpoints, CONTROL_QOS)
        self.create_subscription(LoadReference, "reference", self._on_reference, COMMAND_QOS)
        self.create_service(Trigger, "swarmlink/emergency_stop", self._on_estop)
        self.create_timer(1.0 / values["poll_rate_hz"], self._on_poll)
        self.create_timer(1.0 / values["health_rate_hz"], self._on_health)
        self._command_period_s = values["command_period_s"]
        self.get_logger().info(f"swarmlink on {values['can_interface']}:{self._channel}, vehicles "
                               f"{list(config.vehicle_ids)}, log {values['can_log_path'] or 'off'}")

    def _on_bus_change(self, up: bool, why: str) -> None:
        if up:
            self.get_logger().info(f"CAN bus {self._channel} is back: {why}")
        else:
            self.get_logger().error(f"CAN bus {self._channel} went away ({why}); reopening with back-off")

    def _on_raw_frame(self, frame, is_rx: bool) -> None:
        self._raw_pub.publish(can_frame_to_msg(frame, is_rx, self.get_clock().now().to_msg(), self._channel))

    def _on_setpoints(self, message: VehicleSetpointArray) -> None:
        try:
            self._link.send_tick(setpoints_from_msg(message), time.monotonic())
            self._last_setpoints_s = time.monotonic()
        except ValueError as error:
            # A rejected value never reaches the bus; the vehicles keep their last valid tick (then failsafe).
            self._rejected_setpoints += 1
            self.get_logger().error(f"setpoint tick {message.tick} refused ({self._rejected_setpoints} so far): {error}",
                                    throttle_duration_sec=1.0)

    def _on_reference(self, message: LoadReference) -> None:
        mode = FlightMode(int(message.mode.mode)) if message.mode.mode in FlightMode._value2member_map_ else None
        if mode is None:
            self.get_logger().warning(f"reference with unknown mode {message.mode.mode} ignored")
            return
        arm = mode != FlightMode.IDLE
        if (arm, mode) != (self._arm, self._flight_mode):
            self._arm, self._flight_mode = arm, mode
            self._next_command_s = time.monotonic()  # send now

    def _on_estop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        sent = self._link.send_estop(time.monotonic())
        self._arm = False
        self.get_logger().error(f"EMERGENCY STOP sent to all vehicles ({sent} frames)")
        response.success = sent > 0
        response.message = f"emergency stop sent ({sent} frames); vehicles stay stopped until disarmed"
        return response

    def _on_poll(self) -> None:
        now = time.monotonic()
        if self._flight_mode is not None and now >= self._next_command_s:
            self._link.send_command(self._arm, self._flight_mode, now)
            self._next_command_s = now + self._command_period_s
        online_before = [v.online for v in self._link.vehicles.values()]
        delivered = self._link.poll(now, rx_timestamps=True)  # ages from bus timestamps, not from this call
        self._link.send_due(now)
        stale = self._last_setpoints_s is not None and now - self._last_setpoints_s > SETPOINT_TIMEOUT_S
        changed = stale != self._setpoints_stale
        if changed:
            self._setpoints_stale = stale
            self._setpoint_outages += stale
            if stale:
                self.get_logger().warning(f"no setpoints from the controller for {now - self._last_setpoints_s:.3f} s")
            else:
                self.get_logger().info("setpoints from the controller resumed")
        if changed or online_before != [v.online for v in self._link.vehicles.values()]:
            self._on_health()
        if any(isinstance(item, Telemetry) for item in delivered):
            latest = [v.telemetry for v in self._link.vehicles.values() if v.telemetry is not None]
            self._telemetry_pub.publish(telemetry_to_msg(latest, self.get_clock().now().to_msg()))

    def _on_health(self) -> None:
        message = link_health_to_msg(
            self._link.vehicles.values(), self._link.counters, self.get_clock().now().to_msg(),
            lambda t_s: seconds_to_ros_time(self._clock_offset_s, t_s), self._channel,
            bus_online=self._bus_state.up, tx_errors=self._link.tx_errors, bus_reopens=self._bus_state.reopens)
        message.setpoint_age_s = -1.0 if self._last_setpoints_s is None else time.monotonic() - self._last_setpoints_s
        message.setpoints_stale = self._setpoints_stale
        message.setpoint_outages = self._setpoint_outages
        self._health_pub.publish(message)

    def destroy_node(self) -> None:
        try:
            self._bus.shutdown()  # flushes and closes the CAN log
        finally:
            super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_nodes([SwarmlinkNode], "swarmlink", args)


if __name__ == "__main__":
    sys.exit(main())

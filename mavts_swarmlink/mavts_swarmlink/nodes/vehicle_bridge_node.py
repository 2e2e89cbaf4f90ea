"""The vehicle bridge node: the vehicles' side of the Swarmlink bus in HIL runs.

What each vehicle's flight controller (PX4 in the prototype) does on CAN, for
all vehicles of the simulated plant: every ``1/rate_hz`` it reads the bus and
hands each frame to every vehicle endpoint (each keeps only what is valid,
fresh and addressed to it), publishes what each flight controller must track
on ``plant/vehicle_commands`` (mavts_msgs/VehicleSetpointArray: the latest
valid setpoint, the vehicle-side failsafe setpoint, or motors off), and sends
each vehicle's heartbeat and telemetry built from ``plant/vehicle_states``
(mavts_msgs/VehicleTelemetryArray). Each flight controller's vertical-velocity
and height estimates (its EKF's, which the failsafe descent flies on) are the
simulated truth at its joint: from ``load/state`` (mavts_msgs/LoadState) and the joint's
place on the load, ``vehicle_positions_m``. The protocol and the failsafe live in
:mod:`mavts_swarmlink.vehicle_endpoint` and :mod:`mavts_swarmlink.failsafe_descent`. A bus that goes away is
reopened with a bounded back-off (:class:`mavts_swarmlink.bus.ReopeningBus`); the endpoints count the frames it
refuses to send.
"""
from __future__ import annotations

import sys
import time

from mavts_controller.nodes.node_params import CONTROL_QOS, ParameterError, ParamSpec, declare_parameters, run_nodes
from rclpy.node import Node

from mavts_msgs.msg import LoadState, VehicleSetpointArray, VehicleTelemetryArray
from mavts_swarmlink.bus import open_reopening_bus
from mavts_swarmlink.endpoint_base import receive_time_s
from mavts_swarmlink.failsafe_descent import attachment_height, attachment_vertical_velocity
from mavts_swarmlink.nodes.bus_params import BUS_PARAMETERS, bus_config
from mavts_swarmlink.nodes.conversions import reports_from_msg, setpoint_to_msg
from mavts_swarmlink.protocol import NodeMode
from mavts_swarmlink.vehicle_endpoint import VehicleConfig, VehicleEndpoint, VehicleReport

PARAMETERS = BUS_PARAMETERS + (
    ParamSpec("rate_hz", 200.0, "Hz", "rate of reading the bus and updating the flight controllers", 10.0, 5000.0),
    ParamSpec("keepalive_s", 0.05, "s", "republish unchanged flight-controller setpoints at least this often", 0.005, 1.0,
              runtime=True),
    ParamSpec("vehicle_positions_m", [0.4, 0.0, 0.0, -0.2, 0.34641016151377546, 0.0, -0.2, -0.34641016151377546, 0.0],
              "m, {F_l}", "joints (vehicle COMs) from the load COM, x y z per vehicle id in order (the airframe's "
              "vehicle_positions_m; default prototype_3quad)", -100.0, 100.0),
    ParamSpec("silent_vehicle_ids", [0], "Swarmlink node id",
              "simulated failure: these vehicles' CAN transmitters send nothing (no heartbeat, no telemetry; "
              "they still receive); [0]: none", 0, 15, runtime=True),
)


class VehicleBridgeNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("vehicle_bridge", **kwargs)
        values = declare_parameters(self, PARAMETERS, apply=self._apply_parameters)
        config = dict(values, can_log_path="")  # the load side logs the bus; one log is the capture
        try:
            self._bus, _ = open_reopening_bus(bus_config(config), on_change=self._on_bus_change)
            now = time.monotonic()
            # One bus (one CAN controller) for all simulated vehicles: the bridge reads each
            # frame once and offers it to every endpoint; the endpoints transmit on it.
            self._endpoints = [VehicleEndpoint(VehicleConfig(vehicle_id=int(v), max_thrust_n=values["max_thrust_n"]),
                                               bus=self._bus, start_time_s=now) for v in values["vehicle_ids"]]
        except (ValueError, OSError) as error:
            raise ParameterError(str(error)) from error
        self._reports: dict[int, VehicleReport] = {}
        self._modes = {endpoint.vehicle_id: endpoint.mode for endpoint in self._endpoints}
        self._phases: dict[int, object] = {endpoint.vehicle_id: None for endpoint in self._endpoints}
        self._keepalive_s = values["keepalive_s"]
        flat = [float(v) for v in values["vehicle_positions_m"]]
        if len(flat) != 3 * len(self._endpoints):
            raise ParameterError(f"parameter 'vehicle_positions_m' needs 3 numbers per vehicle "
                                 f"({3 * len(self._endpoints)}), got {len(flat)}")
        self._attachments = [tuple(flat[3 * i:3 * i + 3]) for i in range(len(self._endpoints))]
        self._silent = frozenset(int(v) for v in values["silent_vehicle_ids"]) - {0}
        self._last_signature: tuple | None = None
        self._last_publish_s = -float("inf")
        self._commands_pub = self.create_publisher(VehicleSetpointArray, "plant/vehicle_commands", CONTROL_QOS)
        self.create_subscription(VehicleTelemetryArray, "plant/vehicle_states", self._on_states, CONTROL_QOS)
        self.create_subscription(LoadState, "load/state", self._on_load_state, CONTROL_QOS)
        self.create_timer(1.0 / values["rate_hz"], self._on_timer)
        self.get_logger().info(f"vehicle bridge for vehicles {[e.vehicle_id for e in self._endpoints]} on "
                               f"{values['can_interface']}:{values['can_channel']}")

    def _on_bus_change(self, up: bool, why: str) -> None:
        if up:
            self.get_logger().info(f"CAN bus is back: {why}")
        else:
            self.get_logger().error(f"CAN bus went away ({why}); reopening with back-off")

    def _on_states(self, message: VehicleTelemetryArray) -> None:
        self._reports.update(reports_from_msg(message))

    def _apply_parameters(self, changes: dict) -> None:
        if "silent_vehicle_ids" in changes:
            silent = frozenset(int(v) for v in changes["silent_vehicle_ids"]) - {0}
            if silent != self._silent:
                self.get_logger().warning(f"simulated failure: transmitters of vehicles {sorted(silent)} silent")
            self._silent = silent
        if "keepalive_s" in changes:
            self._keepalive_s = float(changes["keepalive_s"])

    def _on_load_state(self, message: LoadState) -> None:
        now = time.monotonic()
        q, v, w = message.pose.orientation, message.linear_velocity, message.angular_velocity
        p, c = message.pose.position, message.load_com_position
        quaternion, offset = (q.w, q.x, q.y, q.z), (c.x - p.x, c.y - p.y, c.z - p.z)
        for endpoint, attachment in zip(self._endpoints, self._attachments):
            endpoint.estimate(attachment_vertical_velocity(quaternion, (v.x, v.y, v.z), (w.x, w.y, w.z), offset,
                                                           attachment), now,
                              attachment_height(p.z, quaternion, offset, attachment))

    def _on_timer(self) -> None:
        now = time.monotonic()
        while (frame := self._bus.recv(timeout=0.0)) is not None:
            # A frame's age is judged by its bus timestamp, so a late timer call does not make it stale.
            received_s = receive_time_s(frame, now)
            for endpoint in self._endpoints:
                endpoint.handle(frame, received_s)
        outputs = [endpoint.output(now) for endpoint in self._endpoints]
        for endpoint, output in zip(self._endpoints, outputs):
            self._log_mode_change(endpoint.vehicle_id, output.mode)
            self._log_failsafe_phase(endpoint.vehicle_id, endpoint.failsafe_phase(now))
            if endpoint.vehicle_id in self._silent:
                continue
            try:
                endpoint.send_due(now, self._reports.get(endpoint.vehicle_id))
            except ValueError as error:
                self.get_logger().warning(f"vehicle {endpoint.vehicle_id} telemetry not sent: {error}",
                                          throttle_duration_sec=1.0)
        # The flight controllers' setpoints change only with a new tick or mode: publish those at
        # once, and otherwise only as a keepalive (the plant holds the last one).
        signature = tuple((output.mode, output.tick, output.setpoint) for output in outputs)
        if signature == self._last_signature and now - self._last_publish_s < self._keepalive_s:
            return
        self._last_signature, self._last_publish_s = signature, now
        commands = VehicleSetpointArray()
        commands.header.stamp = self.get_clock().now().to_msg()
        commands.header.frame_id = "world"
        for endpoint, output in zip(self._endpoints, outputs):
            commands.setpoints.append(setpoint_to_msg(endpoint.vehicle_id, output.setpoint))
            if output.tick is not None:
                commands.tick = output.tick
        self._commands_pub.publish(commands)

    def _log_mode_change(self, vehicle_id: int, mode: NodeMode) -> None:
        if self._modes.get(vehicle_id) == mode:
            return
        previous, self._modes[vehicle_id] = self._modes.get(vehicle_id), mode
        text = f"vehicle {vehicle_id}: {previous.name if previous is not None else '?'} -> {mode.name}"
        if mode in (NodeMode.FAILSAFE, NodeMode.ESTOPPED):
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)

    def _log_failsafe_phase(self, vehicle_id: int, phase) -> None:
        if self._phases.get(vehicle_id) == phase:
            return
        self._phases[vehicle_id] = phase
        if phase is not None:
            self.get_logger().warning(f"vehicle {vehicle_id}: failsafe {phase.value}")

    def destroy_node(self) -> None:
        try:
            self._bus.shutdown()
        finally:
            super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_nodes([VehicleBridgeNode], "vehicle_bridge", args)


if __name__ == "__main__":
    sys.exit(main())

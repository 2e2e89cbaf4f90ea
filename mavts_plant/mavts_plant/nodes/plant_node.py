"""The plant node: the simulated MAVTS (load + vehicles) in real time.

Subscribes ``plant/vehicle_commands`` (mavts_msgs/VehicleSetpointArray, what
the vehicles' flight controllers receive from the bus) and publishes, once per
control period (100 Hz by default), ``load/state`` (mavts_msgs/LoadState, as
the load's sensors would) and ``plant/vehicle_states``
(mavts_msgs/VehicleTelemetryArray); ``plant/obstacles``
(visualization_msgs/MarkerArray, transient local) shows the scenario's
obstacles to viewers. Stepping, catch-up and ground support are in
:mod:`mavts_plant.plant_runtime`.
"""
from __future__ import annotations

import sys
import time

import numpy as np
from mavts_controller.airframe import build_system_model, load_airframe
from mavts_controller.nodes.conversions import (WORLD_FRAME_ID, load_state_to_msg, point, setpoints_from_msg,
                                                telemetry_to_msg)
from mavts_controller.nodes.node_params import (COMMAND_QOS, CONTROL_QOS, ParameterError, ParamSpec, declare_parameters,
                                                run_nodes)
from rclpy.node import Node
from visualization_msgs.msg import Marker, MarkerArray

from mavts_msgs.msg import LoadState as LoadStateMsg
from mavts_msgs.msg import VehicleSetpointArray, VehicleTelemetryArray
from mavts_plant.plant_runtime import RealTimePlant, build_plant, vehicle_status_flags
from mavts_plant.scenario import load_scenario
from mavts_plant.study.simulator import SimulationSettings

PARAMETERS = (
    ParamSpec("airframe", "prototype_3quad", "", "airframe name or YAML path (mavts_controller/airframes)"),
    ParamSpec("scenario", "hil_demo", "", "scenario name or YAML path (mavts_plant/scenarios)"),
    ParamSpec("seed", 0, "", "seed of the start randomisation and the disturbances", 0, 2**31 - 1),
    ParamSpec("control_period_s", 0.01, "s", "plant period: commands held, states published once per period", 0.001, 0.1),
    ParamSpec("plant_step_s", 0.001, "s", "fixed integration step (<= 1 ms)", 0.0001, 0.001),
    ParamSpec("fc_rate_hz", 500.0, "Hz", "rate of each vehicle's flight controller (inner loop)", 50.0, 2000.0),
    ParamSpec("actuator_time_constant_s", 0.041, "s", "rotor time constant T_a of 1/(1+T_a s) e^(-tau_a s)", 0.001, 1.0),
    ParamSpec("ground", True, "", "ground support at the start height (take-off and landing)"),
    ParamSpec("compile_plant", True, "", "compile the plant step with gcc (cached)"),
    ParamSpec("max_catch_up_periods", 5, "", "periods run in one timer call before skipping (overrun)", 1, 100),
)


class PlantNode(Node):
    def __init__(self) -> None:
        super().__init__("plant")
        values = declare_parameters(self, PARAMETERS)
        try:
            self._airframe = load_airframe(values["airframe"])
            scenario = load_scenario(values["scenario"])
            settings = SimulationSettings(seed=values["seed"], plant_step_s=values["plant_step_s"],
                                          control_period_s=values["control_period_s"], fc_rate_hz=values["fc_rate_hz"],
                                          actuator_time_constant_s=values["actuator_time_constant_s"],
                                          compile_plant=values["compile_plant"])
            plant, disturbance, self._realised = build_plant(self._airframe, scenario, settings)
        except (ValueError, OSError) as error:
            raise ParameterError(str(error)) from error
        ground_z_m = float(self._realised.initial_position_m[2]) if values["ground"] else None
        self._runtime = RealTimePlant(plant, disturbance, start_time_s=time.monotonic(),
                                      max_catch_up_periods=values["max_catch_up_periods"], ground_z_m=ground_z_m)
        self._joint_cos_min = scenario.constraints.joint_cos_min
        self._max_thrust_N = float(self._airframe.vehicle.max_thrust_N)
        self._w_c_m = np.asarray(build_system_model(self._airframe).w_c_m)  # system COM in {F_l}
        self._reported_overruns = 0
        self._latest_commands: VehicleSetpointArray | None = None
        self._state_pub = self.create_publisher(LoadStateMsg, "load/state", CONTROL_QOS)
        self._vehicles_pub = self.create_publisher(VehicleTelemetryArray, "plant/vehicle_states", CONTROL_QOS)
        self._obstacles_pub = self.create_publisher(MarkerArray, "plant/obstacles", COMMAND_QOS)
        self.create_subscription(VehicleSetpointArray, "plant/vehicle_commands", self._on_commands, CONTROL_QOS)
        self.create_timer(values["control_period_s"], self._on_timer)
        self._publish_obstacles()
        self._publish_state()
        self.get_logger().info(
            f"plant ready: {self._airframe.name}, scenario {scenario.name} (seed {values['seed']}), "
            f"n = {plant.n}, start {np.round(self._realised.initial_position_m, 3).tolist()} m, "
            f"compiled = {plant.compiled}, ground = {ground_z_m}")

    def _on_commands(self, message: VehicleSetpointArray) -> None:
        self._latest_commands = message  # converted once per period, in the timer

    def _apply_latest_commands(self) -> None:
        message, self._latest_commands = self._latest_commands, None
        if message is None:
            return
        try:
            commands = dict(setpoints_from_msg(message))
            self._runtime.set_commands([commands[i + 1] for i in range(self._runtime.plant.n)])
        except (KeyError, ValueError) as error:
            self.get_logger().warning(f"plant/vehicle_commands dropped (last command held): {error!r}",
                                      throttle_duration_sec=1.0)

    def _on_timer(self) -> None:
        self._apply_latest_commands()
        if self._runtime.advance_to(time.monotonic()):
            self._publish_state()
        if self._runtime.overruns != self._reported_overruns:
            self._reported_overruns = self._runtime.overruns
            self.get_logger().warning(
                f"plant overrun: {self._runtime.overruns} overruns, {self._runtime.periods_skipped} periods "
                f"skipped; simulated time {self._runtime.sim_time_s:.2f} s", throttle_duration_sec=1.0)

    def _publish_state(self) -> None:
        plant = self._runtime.plant
        stamp = self.get_clock().now().to_msg()
        # p0 = p_l + R0 w_c (5): the load's own COM from the system COM.
        load_com_m = plant.position_m() - plant.rotation() @ self._w_c_m
        self._state_pub.publish(load_state_to_msg(plant.load_state(), stamp, load_com_m))
        self._vehicles_pub.publish(telemetry_to_msg(
            plant.vehicle_states(), stamp, vehicle_status_flags(plant, self._joint_cos_min, self._max_thrust_N),
            list(plant.adaptive_estimates())))

    def _publish_obstacles(self) -> None:
        markers = MarkerArray()
        for index, (centre, radius) in enumerate(zip(self._realised.obstacle_centres_m, self._realised.obstacle_radii_m)):
            marker = Marker(ns="obstacles", id=index, type=Marker.SPHERE, action=Marker.ADD)
            marker.header.frame_id = WORLD_FRAME_ID
            marker.pose.position = point(centre)
            marker.pose.orientation.w = 1.0
            marker.scale.x = marker.scale.y = marker.scale.z = 2.0 * float(radius)
            marker.color.r, marker.color.a = 1.0, 0.5
            markers.markers.append(marker)
        self._obstacles_pub.publish(markers)


def main(args: list[str] | None = None) -> int:
    return run_nodes([PlantNode], "plant", args)


if __name__ == "__main__":
    sys.exit(main())

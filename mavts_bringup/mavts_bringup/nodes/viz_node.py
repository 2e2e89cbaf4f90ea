"""The *viz* node: the running graph served live to Foxglove, and the 3D scene into the recording.

``ros2 run mavts_bringup viz --ros-args -r __ns:=/mavts`` (``scripts/mavts hil --viz`` starts it
with the graph). It serves Foxglove's WebSocket protocol on ``ws://<host>:<port>`` (default
``127.0.0.1:8765``, this machine only) with the channels of :mod:`mavts_plant.study.viz_sink`:
the scene (``/mavts/viz/scene``, at most ``scene_rate_hz``) and the plots (position error, tilt,
joints, thrust, solver, link; at most ``plot_rate_hz``), and publishes the same scene as
``viz/scene_markers`` (visualization_msgs/MarkerArray, frame ``world``, z up; at most
``marker_rate_hz``) for the recorder.

Off the control path, and cheap:

* it lowers itself to the default scheduler at niceness ``NICENESS`` before anything starts (never
  real time, even when started from a real-time shell), so it only gets the CPU the graph leaves;
* no Python runs per message: the topics it draws are subscribed (best effort, depth 1) by a
  sampler node that is never spun, and one timer at the highest of the rates takes the newest
  sample of each (rmw's take; DDS keeps only the newest), so a 100 Hz topic costs nothing
  between two ticks and a slow viewer never holds a publisher back;
* the scene is built by :class:`mavts_plant.study.scene.SceneBuilder` (what changes slowly is
  rebuilt only when it changes) and only while someone takes it: a Foxglove client, or a
  subscriber of ``viz/scene_markers``;
* each WebSocket client has a bounded backlog whose oldest message is dropped when the client
  does not read.

A port it cannot bind is refused at start (exit 2, naming the port and the parameter).
"""
from __future__ import annotations

import os
from typing import Any

import numpy as np
from mavts_controller.airframe import load_airframe
from mavts_controller.nodes.conversions import time_to_seconds
from mavts_controller.nodes.mission_params import MISSION_PARAMETERS
from mavts_controller.nodes.node_params import (COMMAND_QOS, CONTROL_QOS, ParameterError, ParamSpec, declare_parameters,
                                                run_nodes)
from mavts_plant.study import viz_plots
from mavts_plant.study.scene import SceneBuilder, geometry_from_airframe
from mavts_plant.study.viz_sink import DEFAULT_HOST, DEFAULT_PORT, FoxgloveSink, RateGate, VizUnavailable
from rclpy.node import Node
from rclpy.subscription import Subscription
from visualization_msgs.msg import MarkerArray

from mavts_bringup.nodes.conversions import link_plot, markers_of, snapshot_of
from mavts_msgs.msg import (ControllerStatus, LinkHealthArray, LoadReference, LoadState, NominalTrajectory,
                            VehicleSetpointArray, VehicleTelemetryArray)

NICENESS = 19  # the lowest priority of the default scheduler
SCENE_RATE_HZ = 20.0   # a live 3D view; the offline simulator streams 25 Hz (viz_sink.SCENE_RATE_HZ)
PLOT_RATE_HZ = 25.0    # the plots' resolution, a quarter of the 100 Hz control rate
MARKER_RATE_HZ = 5.0   # the scene in the recording (its load/state holds every sample)
FALLBACK_NAMES = {ControllerStatus.FALLBACK_NONE: "none", ControllerStatus.FALLBACK_SHIFTED: "shifted",
                  ControllerStatus.FALLBACK_TERMINAL: "terminal", ControllerStatus.FALLBACK_HOLD: "hold"}

PARAMETERS = (
    ParamSpec("airframe", "prototype_3quad", "", "airframe name or YAML path (load box, joints, T_m)"),
    *MISSION_PARAMETERS,
    ParamSpec("joint_cos_min", 0.7, "1", "joint range L_c drawn against the joint angles (14)", 0.01, 0.99),
    ParamSpec("host", DEFAULT_HOST, "", "address the WebSocket server binds (default: this machine only)"),
    ParamSpec("port", DEFAULT_PORT, "", "TCP port of the WebSocket server (0: any free port)", 0, 65535),
    ParamSpec("scene_rate_hz", SCENE_RATE_HZ, "Hz", "highest rate of the 3D scene", 1.0, 100.0),
    ParamSpec("plot_rate_hz", PLOT_RATE_HZ, "Hz", "highest rate of the plot channels", 1.0, 100.0),
    ParamSpec("marker_rate_hz", MARKER_RATE_HZ, "Hz", "highest rate of viz/scene_markers", 0.1, 100.0),
    ParamSpec("publish_markers", True, "", "also publish the scene as viz/scene_markers (MarkerArray)"),
)
# Taken at the timer's rate (newest sample only); the reference is rare and latched: a callback keeps it.
SAMPLED_TOPICS = {"load/state": LoadState, "plant/vehicle_states": VehicleTelemetryArray,
                  "controller/setpoints": VehicleSetpointArray, "controller/nominal": NominalTrajectory,
                  "controller/status": ControllerStatus, "swarmlink/link_health": LinkHealthArray,
                  "vehicles/telemetry": VehicleTelemetryArray}


def lower_priority(niceness: int = NICENESS) -> None:
    """This process (and the threads it starts later) under SCHED_OTHER at ``niceness``: never real time."""
    if os.sched_getscheduler(0) != os.SCHED_OTHER:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    current = os.nice(0)
    if current < niceness:
        os.nice(niceness - current)


def take_newest(subscription: Subscription) -> Any | None:
    """The newest message of a depth-1 subscription that nobody spins, or None when none came since the last take."""
    with subscription.handle:
        taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
    return None if taken is None else taken[0]


class VizNode(Node):
    def __init__(self) -> None:
        super().__init__("viz")
        v = declare_parameters(self, PARAMETERS)
        flat = [float(x) for x in v["obstacles"]]
        if flat != [0.0] and len(flat) % 4:
            raise ParameterError(f"parameter 'obstacles' needs 4 numbers per sphere, got {len(flat)}")
        spheres = np.array(flat if flat != [0.0] else [], dtype=float).reshape(-1, 4)
        try:
            airframe = load_airframe(v["airframe"])
        except (ValueError, OSError) as error:
            raise ParameterError(f"parameter 'airframe' = {v['airframe']!r}: {error}") from error
        self._geometry = geometry_from_airframe(airframe, spheres[:, :3], spheres[:, 3],
                                                (v["tilt_cos_min"], v["tilt_cos_max"]), v["joint_cos_min"])
        self._builder = SceneBuilder(self._geometry)
        try:
            self._sink = FoxgloveSink()
            port = self._sink.serve(v["host"], int(v["port"]), flag="parameter 'port'")
        except VizUnavailable as error:
            raise ParameterError(str(error)) from error
        # Never added to an executor: its subscriptions only fill their depth-1 queues for take_newest.
        self._sampler = Node(f"{self.get_name()}_sampler", cli_args=["--ros-args", "-r",
                                                                    f"__node:={self.get_name()}_sampler"],
                             start_parameter_services=False, enable_rosout=False)
        self._subscriptions_taken = {topic: self._sampler.create_subscription(kind, topic, lambda _: None, CONTROL_QOS)
                                     for topic, kind in SAMPLED_TOPICS.items()}
        self._latest: dict[str, Any] = {topic: None for topic in SAMPLED_TOPICS}
        self._reference: LoadReference | None = None
        self.create_subscription(LoadReference, "reference", self._on_reference, COMMAND_QOS)
        self._markers = self.create_publisher(MarkerArray, "viz/scene_markers", 1) if v["publish_markers"] else None
        self._gates = {"scene": RateGate(v["scene_rate_hz"]), "plots": RateGate(v["plot_rate_hz"]),
                       "markers": RateGate(v["marker_rate_hz"])}
        self.create_timer(1.0 / max(v["scene_rate_hz"], v["plot_rate_hz"], v["marker_rate_hz"]), self._tick)
        self.get_logger().info(f"viz: Foxglove WebSocket on ws://{v['host']}:{port}; scene <= {v['scene_rate_hz']} Hz, "
                               f"plots <= {v['plot_rate_hz']} Hz, markers <= {v['marker_rate_hz']} Hz; "
                               f"niceness {os.nice(0)}")

    def _on_reference(self, message: LoadReference) -> None:
        self._reference = message

    def _take_all(self) -> None:
        for topic, subscription in self._subscriptions_taken.items():
            message = take_newest(subscription)
            if message is not None:
                self._latest[topic] = message

    def _tick(self) -> None:
        listening = self._sink.listening()
        wants_markers = self._markers is not None and self._markers.get_subscription_count() > 0
        self._take_all()  # also when nobody looks: the queues hold the newest sample, never a stale one
        state: LoadState | None = self._latest["load/state"]
        if not (listening or wants_markers) or state is None:
            return
        t_s = time_to_seconds(state.header.stamp)  # each gate passes a sample at most once
        due = {stream: gate.ready(t_s) for stream, gate in self._gates.items()
               if (listening if stream != "markers" else wants_markers)}
        if not any(due.values()):
            return
        snapshot = snapshot_of(state, self._latest["plant/vehicle_states"], self._latest["controller/setpoints"],
                               self._latest["controller/nominal"], self._reference)
        now_ns = self.get_clock().now().nanoseconds
        if due.get("plots"):
            self._send_plots(snapshot, now_ns)
        if due.get("scene") or due.get("markers"):
            entities = self._builder.build(snapshot)
            if due.get("scene"):
                self._sink.log_scene(entities, state.header.stamp.sec * 1_000_000_000 + state.header.stamp.nanosec,
                                     now_ns)
            if due.get("markers"):
                self._markers.publish(markers_of(entities, state.header.stamp))

    def _send_plots(self, snapshot: Any, now_ns: int) -> None:
        for name, values in viz_plots.state_plots(self._geometry, snapshot).items():
            self._sink.log_plot(name, values, now_ns)
        status: ControllerStatus | None = self._latest["controller/status"]
        if status is not None:
            self._sink.log_plot("solver", viz_plots.solver(
                snapshot.t_s, status.solve_time_s, status.solve_success, FALLBACK_NAMES.get(status.fallback, "unknown"),
                status.mpc_solves, status.mpc_failures), now_ns)
        health: LinkHealthArray | None = self._latest["swarmlink/link_health"]
        if health is not None:
            self._sink.log_plot("link", link_plot(snapshot.t_s, health, self._latest["vehicles/telemetry"]), now_ns)

    def destroy_node(self) -> None:
        self._sink.close()
        self._sampler.destroy_node()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    lower_priority()
    return run_nodes([VizNode], "viz", args)


if __name__ == "__main__":
    raise SystemExit(main())

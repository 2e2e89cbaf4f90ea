"""Messages to and from the viewer's core types for the bring-up's nodes (the ``viz`` node).

Messages in, :class:`mavts_plant.study.scene.Snapshot` fields out (frames unchanged: {E},
z down); the scene's entities (already in the viewer frame, z up) out as
``visualization_msgs/MarkerArray``, so a recording of the run holds the scene too.
"""
from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from mavts_controller.nodes.conversions import array3, rotation, time_to_seconds
from mavts_plant.study.scene import VIEW_FRAME, Entity, Shape, Snapshot
from mavts_plant.study.viz_plots import link
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from mavts_msgs.msg import LinkHealthArray, LoadReference, LoadState, NominalTrajectory, VehicleSetpointArray
from mavts_msgs.msg import VehicleTelemetry, VehicleTelemetryArray

_MARKER_TYPES = {"cube": Marker.CUBE, "sphere": Marker.SPHERE, "arrow": Marker.ARROW, "lines": Marker.LINE_LIST}
_DROP_COUNTERS = ("frames_corrupt", "frames_out_of_range", "frames_duplicate", "frames_out_of_order", "frames_stale",
                  "frames_unknown_id", "frames_wrong_length")


def snapshot_of(state: LoadState, vehicles: VehicleTelemetryArray | None, setpoints: VehicleSetpointArray | None,
                nominal: NominalTrajectory | None, reference: LoadReference | None) -> Snapshot:
    """The scene's snapshot from the newest messages (any but the load state may be missing)."""
    snapshot = Snapshot(t_s=time_to_seconds(state.header.stamp), position_m=array3(state.pose.position),
                        rotation=rotation(state.pose.orientation))
    if vehicles is not None and vehicles.vehicles:
        snapshot.vehicle_rotation = np.array([rotation(v.attitude, "attitude") for v in vehicles.vehicles])
        snapshot.thrust_N = np.array([v.thrust_n for v in vehicles.vehicles])
    if setpoints is not None and setpoints.setpoints:
        snapshot.vehicle_rotation_cmd = np.array([rotation(s.attitude, "attitude") for s in setpoints.setpoints])
        snapshot.thrust_cmd_N = np.array([s.thrust_n for s in setpoints.setpoints])
    if nominal is not None and nominal.poses:
        snapshot.nominal_positions_m = np.array([array3(p.position) for p in nominal.poses])
        snapshot.tube_position_m = float(nominal.tube.position_m)
    if reference is not None:
        snapshot.goal_position_m = array3(reference.target_pose.position)
        snapshot.goal_rotation = rotation(reference.target_pose.orientation)
    return snapshot


def link_plot(t_s: float, health: LinkHealthArray, telemetry: VehicleTelemetryArray | None) -> dict:
    """The ``link`` plot: per vehicle online and frames dropped, failsafe flags from the vehicles' telemetry."""
    failsafe = [] if telemetry is None else [bool(v.status & VehicleTelemetry.STATUS_FAILSAFE)
                                             for v in telemetry.vehicles]
    dropped = [sum(getattr(n, c) for c in _DROP_COUNTERS) for n in health.nodes]
    return link(t_s, [n.online for n in health.nodes], failsafe, dropped, health.setpoint_age_s,
                health.setpoints_stale, health.setpoint_outages)


def _color(rgba: Sequence[float]) -> ColorRGBA:
    return ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))


def _marker(shape: Shape, namespace: str, index: int, stamp: Time) -> Marker:
    m = Marker(ns=namespace, id=index, type=_MARKER_TYPES[shape.kind], action=Marker.ADD)
    m.header.frame_id, m.header.stamp = VIEW_FRAME, stamp
    m.pose.position = Point(x=shape.position_m[0], y=shape.position_m[1], z=shape.position_m[2])
    w, x, y, z = shape.orientation_wxyz
    m.pose.orientation.w, m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z = w, x, y, z
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in shape.size_m)
    if shape.kind == "lines":
        m.scale.y = m.scale.z = 0.0
        m.points = [Point(x=p[0], y=p[1], z=p[2]) for p in shape.points_m]
        m.colors = [_color(c) for c in shape.colors]
    m.color = _color(shape.color)
    return m


def markers_of(entities: Iterable[Entity], stamp: Time) -> MarkerArray:
    """The scene as one MarkerArray: a DELETEALL first (entities change their shape count), then one marker per shape."""
    clear = Marker(action=Marker.DELETEALL)
    clear.header.frame_id, clear.header.stamp = VIEW_FRAME, stamp
    markers = [clear]
    for entity in entities:
        markers += [_marker(s, entity.id, i, stamp) for i, s in enumerate(entity.shapes)]
    return MarkerArray(markers=markers)


"""The 3D scene and the plotted values of a MAVTS flight, for a viewer (ROS-free, viewer-free).

One builder serves the offline simulator (:mod:`mavts_plant.study.viz_sim`) and the HIL
graph's ``viz`` node: both fill a :class:`Snapshot` and get back plain :class:`Entity`
objects (cubes, spheres, arrows, lines) that :mod:`mavts_plant.study.viz_sink` turns into
Foxglove ``SceneUpdate`` messages and the ``viz`` node into ``visualization_msgs/MarkerArray``.

Frames. MAVTS's world frame {E} has gravity along +e3 (z down). Foxglove's 3D panel is z up,
so every position and attitude is rotated once, here, by ``VIEW_FROM_WORLD`` = R_x(pi) =
diag(1, -1, -1) into the viewer frame ``world`` (x kept, y and z flipped):
``p_view = C p``, ``R_view = C R`` (a body's own axes are kept, so a vehicle's body z still
points along its thrust's opposite). Nothing else in the project converts for a viewer.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
from mavts_controller.so3 import quaternion_from_rotation

VIEW_FRAME = "world"
VIEW_FROM_WORLD = np.diag([1.0, -1.0, -1.0])  # R_x(pi): {E} (z down) -> viewer (z up)
VIEW_SIGNS = np.diag(VIEW_FROM_WORLD)         # the same on row vectors: p_view = p * VIEW_SIGNS
THRUST_ARROW_M_PER_N = 0.5 / 30.0  # arrow length per newton: T_m of the paper's vehicle ~ 0.55 m
AXIS_LENGTH_M = 0.25               # body-frame triads
RGBA = tuple[float, float, float, float]
LOAD_RGBA: RGBA = (0.55, 0.45, 0.30, 0.9)
VEHICLE_RGBA: RGBA = (0.2, 0.2, 0.25, 0.8)
THRUST_RGBA: RGBA = (1.0, 0.55, 0.0, 1.0)
THRUST_CMD_RGBA: RGBA = (0.2, 0.6, 1.0, 0.9)
JOINT_RGBA: RGBA = (0.9, 0.9, 0.9, 1.0)
OBSTACLE_RGBA: RGBA = (0.8, 0.1, 0.1, 0.9)
GROWN_RGBA: RGBA = (0.8, 0.1, 0.1, 0.2)
NOMINAL_RGBA: RGBA = (0.1, 0.8, 0.3, 1.0)
TUBE_RGBA: RGBA = (0.1, 0.8, 0.3, 0.12)
GOAL_RGBA: RGBA = (1.0, 0.9, 0.0, 0.9)
AXIS_RGBA: tuple[RGBA, RGBA, RGBA] = ((1.0, 0.0, 0.0, 1.0), (0.0, 0.8, 0.0, 1.0), (0.0, 0.3, 1.0, 1.0))
IDENTITY_WXYZ = (1.0, 0.0, 0.0, 0.0)
TRIAD_COLORS = tuple(c for c in AXIS_RGBA for _ in range(2))  # one per line end
JOINT_SIZE_M = (0.08, 0.08, 0.08)  # joint sphere diameter


@dataclass(frozen=True)
class Shape:
    """One primitive in the viewer frame (z up).

    ``kind``: ``cube`` / ``sphere`` (``size_m`` = full extents along the shape's axes),
    ``arrow`` (along the shape's +x; ``size_m`` = (length, shaft diameter, head diameter)),
    ``lines`` (``points_m`` pairs, a line list; ``colors`` one per point; ``size_m[0]`` = width).
    """

    kind: str
    position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation_wxyz: tuple[float, float, float, float] = IDENTITY_WXYZ
    size_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    color: RGBA = (1.0, 1.0, 1.0, 1.0)
    points_m: tuple[tuple[float, float, float], ...] = ()
    colors: tuple[RGBA, ...] = ()


@dataclass(frozen=True)
class Entity:
    """A named group of shapes, replaced as a whole by the next scene with the same ``id``."""

    id: str
    shapes: tuple[Shape, ...]


@dataclass(frozen=True)
class SceneGeometry:
    """What does not change during a run.

    Attributes
    ----------
    load_dimensions_m : (3,) the load box along {F_l} x, y, z [m].
    com_in_load_m : (3,) w_c, the system COM in {F_l} [m] (the load box centre is p0 - R0 w_c).
    joint_offsets_m : (n, 3) l_i, joint (= vehicle COM) positions in {F_c} [m].
    arm_length_m : vehicle rotor arm [m] (the drawn vehicle's radius).
    max_thrust_N : T_m [N].
    obstacle_centres_m : (k, 3) [m; {E}]; obstacle_radii_m : (k,) [m].
    tilt_cos_band : (a, b) of a <= e3' R0 e3 <= b.
    joint_cos_min : L_c of e3' R0' R_i e3 >= L_c (14).
    """

    load_dimensions_m: np.ndarray
    com_in_load_m: np.ndarray
    joint_offsets_m: np.ndarray
    arm_length_m: float
    max_thrust_N: float
    obstacle_centres_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    obstacle_radii_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tilt_cos_band: tuple[float, float] = (0.8, 0.85)
    joint_cos_min: float = 0.7

    @property
    def n(self) -> int:
        return int(self.joint_offsets_m.shape[0])


def geometry_from_airframe(airframe, obstacle_centres_m=(), obstacle_radii_m=(), tilt_cos_band=None,
                           joint_cos_min=None) -> SceneGeometry:
    """The scene geometry of an airframe (``mavts_controller.airframe.Airframe``) and a scenario's obstacles."""
    from mavts_controller.airframe import build_system_model
    model = build_system_model(airframe)
    centres = np.asarray(obstacle_centres_m, dtype=float).reshape(-1, 3)
    radii = np.asarray(obstacle_radii_m, dtype=float).reshape(-1)
    if centres.shape[0] != radii.shape[0]:
        raise ValueError(f"obstacles: {centres.shape[0]} centres but {radii.shape[0]} radii")
    band = tilt_cos_band or (airframe.limits.tilt_cos_min, airframe.limits.tilt_cos_max)
    return SceneGeometry(load_dimensions_m=np.asarray(airframe.load.dimensions_m, dtype=float),
                         com_in_load_m=np.asarray(model.w_c_m, dtype=float),
                         joint_offsets_m=np.asarray(model.l_m, dtype=float),
                         arm_length_m=float(airframe.vehicle.arm_length_m),
                         max_thrust_N=float(airframe.vehicle.max_thrust_N),
                         obstacle_centres_m=centres, obstacle_radii_m=radii,
                         tilt_cos_band=(float(band[0]), float(band[1])),
                         joint_cos_min=float(airframe.joint_cos_min if joint_cos_min is None else joint_cos_min))


@dataclass
class Snapshot:
    """One instant of a flight, in MAVTS's frames ({E}, z down); None/NaN where a source has nothing.

    Attributes
    ----------
    t_s : time of the load sample [s] (simulated time, or the HIL stamp).
    position_m : (3,) p0, system COM [m; {E}]; rotation : (3, 3) R0.
    vehicle_rotation : (n, 3, 3) R_i (measured); vehicle_rotation_cmd : (n, 3, 3) R_bar_i.
    thrust_N : (n,) measured T_i [N]; thrust_cmd_N : (n,) commanded T_i [N].
    nominal_positions_m : (K, 3) the nominal trajectory p_bar over the horizon [m; {E}].
    tube_position_m : position tube radius [m].
    goal_position_m : (3,) p0d [m; {E}]; goal_rotation : (3, 3) R0d.
    """

    t_s: float
    position_m: np.ndarray
    rotation: np.ndarray
    vehicle_rotation: np.ndarray | None = None
    vehicle_rotation_cmd: np.ndarray | None = None
    thrust_N: np.ndarray | None = None
    thrust_cmd_N: np.ndarray | None = None
    nominal_positions_m: np.ndarray | None = None
    tube_position_m: float = math.nan
    goal_position_m: np.ndarray | None = None
    goal_rotation: np.ndarray | None = None


def view_point(p_m: np.ndarray) -> tuple[float, float, float]:
    """A point of {E} in the viewer frame."""
    x, y, z = (float(v) for v in p_m)
    return (x, -y, -z)  # VIEW_FROM_WORLD @ p


def view_points(p_m: np.ndarray) -> tuple[tuple[float, float, float], ...]:
    """(k, 3) points of {E} in the viewer frame."""
    return tuple((x, y, z) for x, y, z in (np.asarray(p_m, dtype=float).reshape(-1, 3) * VIEW_SIGNS).tolist())


def view_rotation(R: np.ndarray) -> np.ndarray:
    """A body's attitude (body -> {E}) as body -> viewer."""
    return VIEW_FROM_WORLD @ np.asarray(R, dtype=float)


def quaternion_wxyz(R: np.ndarray) -> tuple[float, float, float, float]:
    w, x, y, z = quaternion_from_rotation(R).tolist()
    return (w, x, y, z)


def quaternion_x_to(d: Sequence[float]) -> tuple[float, float, float, float]:
    """The shortest rotation taking +x to the direction of ``d`` (arrows point along their +x), as (w, x, y, z).

    Half-way between e1 and d: q ~ (1 + e1.d, e1 x d) = (1 + dx, 0, -dz, dy); for d = -e1 any half
    turn about an axis normal to x will do (z).
    """
    dx, dy, dz = (float(v) for v in d)
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    if length < 1e-12:
        return IDENTITY_WXYZ
    w = 1.0 + dx / length
    if w < 1e-9:
        return (0.0, 0.0, 0.0, 1.0)
    y, z = -dz / length, dy / length
    norm = math.sqrt(w * w + y * y + z * z)
    return (w / norm, 0.0, y / norm, z / norm)


def triad(origin_m: np.ndarray, R: np.ndarray, length_m: float = AXIS_LENGTH_M, width_m: float = 0.02) -> Shape:
    """The x, y, z axes (red, green, blue) of a frame at ``origin_m`` with attitude ``R`` ({E})."""
    o = np.asarray(origin_m, dtype=float)
    ends = o + length_m * np.asarray(R, dtype=float).T  # row k: the tip of axis k
    points = view_points(np.stack([o, ends[0], o, ends[1], o, ends[2]]))
    return Shape("lines", size_m=(width_m, 0.0, 0.0), points_m=points, colors=TRIAD_COLORS)


def thrust_arrow(origin_m: np.ndarray, R: np.ndarray, thrust_N: float, color: RGBA, diameter_m: float) -> Shape:
    """The thrust vector -T R e3 at ``origin_m``, drawn ``THRUST_ARROW_M_PER_N`` long per newton."""
    e3 = np.asarray(R, dtype=float)[:, 2]
    length = max(float(thrust_N), 0.0) * THRUST_ARROW_M_PER_N
    return Shape("arrow", position_m=view_point(origin_m),
                 orientation_wxyz=quaternion_x_to((-e3[0], e3[1], e3[2])),  # -C R e3, C = diag(1, -1, -1)
                 size_m=(length, diameter_m, 2.5 * diameter_m), color=color)


def sphere(centre_m: np.ndarray, radius_m: float, color: RGBA) -> Shape:
    d = 2.0 * float(radius_m)
    return Shape("sphere", position_m=view_point(centre_m), size_m=(d, d, d), color=color)


def joint_positions_m(geometry: SceneGeometry, snapshot: Snapshot) -> np.ndarray:
    """(n, 3) joints = vehicle COMs, p0 + R0 l_i [m; {E}]."""
    return np.asarray(snapshot.position_m) + geometry.joint_offsets_m @ np.asarray(snapshot.rotation).T


def _key(*arrays: Any) -> tuple:
    """A cache key of arrays that may be None (their bytes: equal values, equal key)."""
    return tuple(None if a is None else np.asarray(a, dtype=float).tobytes() for a in arrays)


class SceneBuilder:
    """:func:`build_scene` for one run's geometry, with what changes slowly built once per value.

    The obstacles never change; the grown obstacles change with the tube radius, the nominal with
    each MPC plan (10 Hz), the goal with the reference: each is rebuilt only when its inputs
    change, so a scene costs the load and the vehicles. The entities are the same as
    :func:`build_scene`'s.
    """

    def __init__(self, geometry: SceneGeometry) -> None:
        self.geometry = geometry
        self._box_size = tuple(float(v) for v in geometry.load_dimensions_m)
        self._obstacles = Entity("obstacles", tuple(sphere(c, r, OBSTACLE_RGBA) for c, r in
                                                    zip(geometry.obstacle_centres_m, geometry.obstacle_radii_m)))
        self._cached: dict[str, tuple[tuple, Entity]] = {}

    def _once(self, name: str, key: tuple, make: Callable[[], Entity]) -> Entity:
        cached = self._cached.get(name)
        if cached is None or cached[0] != key:
            cached = (key, make())
            self._cached[name] = cached
        return cached[1]

    def build(self, snapshot: Snapshot) -> list[Entity]:
        """Every entity of the scene at ``snapshot``: load, vehicles, joints, obstacles, nominal with tube, goal."""
        g = self.geometry
        p0, R0 = np.asarray(snapshot.position_m, dtype=float), np.asarray(snapshot.rotation, dtype=float)
        box_centre = p0 - R0 @ g.com_in_load_m
        entities = [Entity("load", (
            Shape("cube", position_m=view_point(box_centre), orientation_wxyz=quaternion_wxyz(view_rotation(R0)),
                  size_m=self._box_size, color=LOAD_RGBA),
            triad(p0, R0, 1.5 * AXIS_LENGTH_M, 0.03)))]
        joints = joint_positions_m(g, snapshot)
        joint_points = view_points(joints)
        centre_point = view_point(box_centre)
        rods = []
        arm = 2.0 * g.arm_length_m
        for i, joint in enumerate(joints):
            shapes = [Shape("sphere", position_m=joint_points[i], size_m=JOINT_SIZE_M, color=JOINT_RGBA)]
            rods += [centre_point, joint_points[i]]
            if snapshot.vehicle_rotation is not None:
                R_i = np.asarray(snapshot.vehicle_rotation[i], dtype=float)
                shapes += [Shape("cube", position_m=joint_points[i],
                                 orientation_wxyz=quaternion_wxyz(view_rotation(R_i)), size_m=(arm, arm, 0.03),
                                 color=VEHICLE_RGBA), triad(joint, R_i)]
                if snapshot.thrust_N is not None:
                    shapes.append(thrust_arrow(joint, R_i, float(snapshot.thrust_N[i]), THRUST_RGBA, 0.03))
            if snapshot.vehicle_rotation_cmd is not None and snapshot.thrust_cmd_N is not None:
                shapes.append(thrust_arrow(joint, np.asarray(snapshot.vehicle_rotation_cmd[i]),
                                           float(snapshot.thrust_cmd_N[i]), THRUST_CMD_RGBA, 0.015))
            entities.append(Entity(f"vehicle_{i + 1}", tuple(shapes)))
        entities.append(Entity("joint_rods", (Shape("lines", size_m=(0.015, 0.0, 0.0), points_m=tuple(rods),
                                                    colors=(JOINT_RGBA,) * len(rods)),)))
        tube = float(snapshot.tube_position_m) if math.isfinite(snapshot.tube_position_m) else 0.0
        entities.append(self._obstacles)
        entities.append(self._once("obstacles_grown", (tube,), lambda: Entity("obstacles_grown", tuple(
            sphere(c, r + tube, GROWN_RGBA) for c, r in zip(g.obstacle_centres_m, g.obstacle_radii_m)))))
        entities.append(self._once("nominal", (tube, *_key(snapshot.nominal_positions_m)),
                                   lambda: Entity("nominal", nominal_shapes(snapshot.nominal_positions_m, tube))))
        entities.append(self._once("goal", _key(snapshot.goal_position_m, snapshot.goal_rotation),
                                   lambda: Entity("goal", goal_shapes(snapshot))))
        return entities


def build_scene(geometry: SceneGeometry, snapshot: Snapshot) -> list[Entity]:
    """Every entity of the scene at ``snapshot`` (one scene; a stream builds with :class:`SceneBuilder`)."""
    return SceneBuilder(geometry).build(snapshot)


def goal_shapes(snapshot: Snapshot) -> tuple[Shape, ...]:
    """The goal as a sphere with the goal attitude's frame (nothing without a goal)."""
    if snapshot.goal_position_m is None:
        return ()
    R = np.eye(3) if snapshot.goal_rotation is None else snapshot.goal_rotation
    return (sphere(snapshot.goal_position_m, 0.06, GOAL_RGBA),
            triad(snapshot.goal_position_m, R, 1.5 * AXIS_LENGTH_M, 0.015))


def nominal_shapes(positions_m: np.ndarray | None, tube_m: float) -> tuple[Shape, ...]:
    """The nominal trajectory as a polyline and the position tube as a sphere of radius ``tube_m`` per knot."""
    if positions_m is None:
        return ()
    knots = [p for p in np.asarray(positions_m, dtype=float).reshape(-1, 3) if np.all(np.isfinite(p))]
    if not knots:
        return ()
    segments = [view_point(q) for a, b in zip(knots[:-1], knots[1:]) for q in (a, b)]
    shapes = [Shape("lines", size_m=(0.02, 0.0, 0.0), points_m=tuple(segments), colors=(NOMINAL_RGBA,) * len(segments))]
    if tube_m > 0.0:
        shapes += [sphere(p, tube_m, TUBE_RGBA) for p in knots]
    return tuple(shapes)

"""Decision logic (paper 5.3.1-5.3.2, the *Decision* node), ROS-free.

The operator's inputs (a goal pose, joystick sticks, mode requests) become
the load reference the Controller tracks. Three pieces live here:

* the flight-mode machine (idle, take-off, flight, hold, landing) with the
  transitions a pilot expects;
* validation of every goal against the admissible state set of Problem 1
  (finite, a rotation, inside the tilt band and the workspace, outside
  every obstacle grown by a margin), so a bad goal is refused with a reason
  and the last valid reference stays in force;
* joystick integration: the sticks move the goal at bounded speed, and a
  move that would leave the admissible set is not applied;
* the reaction to a vehicle the link marks offline: airborne, HOLD where the
  load is at once, then LANDING ("land here") once it has stayed offline for
  ``offline_hold_s``; no TAKEOFF or FLIGHT request is taken while one is offline.

Frames: world {E} with z DOWN (an altitude of h metres is z = -h).
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mavts_controller.so3 import exp_so3, log_so3, project_to_so3, rotation_from_quaternion
from mavts_controller.state import LoadReference, LoadState

FloatArray = NDArray[np.float64]

E3 = np.array([0.0, 0.0, 1.0])
# A quaternion farther than this from unit norm is a malformed goal, not
# rounding noise from a serialiser.
QUATERNION_NORM_TOLERANCE = 1e-3


class FlightMode(enum.IntEnum):
    """Flight modes; values equal the constants of mavts_msgs/FlightMode.

    Each member is declared with its :attr:`reference_mode`, the mode name carried by :class:`LoadReference`.
    (Swarmlink's wire enum ``mavts_swarmlink.protocol.FlightMode`` has the same values; neither core imports the
    other, and a test checks that the two agree.)
    """

    reference_mode: str

    def __new__(cls, value: int, reference_mode: str) -> FlightMode:
        member = int.__new__(cls, value)
        member._value_ = value
        member.reference_mode = reference_mode
        return member

    IDLE = 0, "idle"
    TAKEOFF = 1, "take_off"
    FLIGHT = 2, "flight"
    HOLD = 3, "hold"
    LANDING = 4, "landing"


# Transitions an operator may request. TAKEOFF -> FLIGHT and LANDING -> IDLE
# also happen by themselves once the take-off pose is reached or the load
# has landed. There is no way to IDLE in the air: disarming a lifting
# system above ground drops the load.
ALLOWED_REQUESTS: dict[FlightMode, frozenset[FlightMode]] = {
    FlightMode.IDLE: frozenset({FlightMode.TAKEOFF}),
    FlightMode.TAKEOFF: frozenset({FlightMode.FLIGHT, FlightMode.HOLD, FlightMode.LANDING}),
    FlightMode.FLIGHT: frozenset({FlightMode.HOLD, FlightMode.LANDING}),
    FlightMode.HOLD: frozenset({FlightMode.FLIGHT, FlightMode.LANDING}),
    FlightMode.LANDING: frozenset({FlightMode.HOLD}),
}


@dataclass(frozen=True)
class Obstacle:
    """A sphere the system COM must stay out of [m; {E}]."""

    center_m: tuple[float, float, float]
    radius_m: float


@dataclass(frozen=True)
class DecisionLimits:
    """Admissible set and operator limits used by the Decision logic.

    Attributes
    ----------
    tilt_cos_band : (a, b) bounds on e3' R0 e3 of any goal attitude [-].
    workspace_min_m, workspace_max_m : box the goal position must lie in [m; {E}].
    obstacles : spheres a goal must keep ``obstacle_margin_m`` away from.
    obstacle_margin_m : extra clearance from an obstacle's surface [m]
        (the position tube radius is the natural choice).
    takeoff_height_m : climb of the take-off pose above the ground pose [m].
    vertical_lead_m : during take-off and landing the reference leads the
        measured height by at most this much [m], so climbs and descents stay
        gentle instead of the NMPC's fastest admissible motion.
    position_tolerance_m, attitude_tolerance_rad : "pose reached" bounds
        that end TAKEOFF (-> FLIGHT) and LANDING (-> IDLE).
    landed_speed_m_s : speed below which the load counts as at rest [m/s].
    joystick_max_speed_m_s : goal speed at full stick [m/s].
    joystick_max_yaw_rate_rad_s : goal yaw rate at full stick [rad/s].
    joystick_deadband : stick magnitude ignored around centre [-].
    offline_hold_s : a vehicle offline this long in HOLD turns the hold into a landing [s].
    """

    tilt_cos_band: tuple[float, float] = (0.8, 0.85)
    workspace_min_m: tuple[float, float, float] = (-20.0, -20.0, -30.0)
    workspace_max_m: tuple[float, float, float] = (20.0, 20.0, 15.0)
    obstacles: tuple[Obstacle, ...] = ()
    obstacle_margin_m: float = 0.3
    takeoff_height_m: float = 2.0
    vertical_lead_m: float = 0.5
    position_tolerance_m: float = 0.15
    attitude_tolerance_rad: float = 0.1
    landed_speed_m_s: float = 0.1
    joystick_max_speed_m_s: float = 1.0
    joystick_max_yaw_rate_rad_s: float = 0.5
    joystick_deadband: float = 0.05
    offline_hold_s: float = 2.0

    def __post_init__(self) -> None:
        low, high = (float(v) for v in self.tilt_cos_band)
        if not (-1.0 <= low <= high <= 1.0):
            raise ValueError(f"tilt_cos_band must satisfy -1 <= a <= b <= 1, got {self.tilt_cos_band}")
        if any(lo >= hi for lo, hi in zip(self.workspace_min_m, self.workspace_max_m)):
            raise ValueError(f"workspace_min_m {self.workspace_min_m} must be below workspace_max_m "
                             f"{self.workspace_max_m} on every axis")
        if not math.isfinite(float(self.vertical_lead_m)) or self.vertical_lead_m <= 0.0:
            raise ValueError(f"vertical_lead_m must be finite and > 0, got {self.vertical_lead_m}")
        for name in ("obstacle_margin_m", "takeoff_height_m", "position_tolerance_m", "attitude_tolerance_rad",
                     "landed_speed_m_s", "joystick_max_speed_m_s", "joystick_max_yaw_rate_rad_s",
                     "offline_hold_s"):
            value = float(getattr(self, name))
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if not 0.0 <= self.joystick_deadband < 1.0:
            raise ValueError(f"joystick_deadband must be in [0, 1), got {self.joystick_deadband}")
        for index, obstacle in enumerate(self.obstacles):
            if obstacle.radius_m <= 0.0:
                raise ValueError(f"obstacles[{index}].radius_m must be > 0, got {obstacle.radius_m}")


def rotation_from_goal_quaternion(q_wxyz: ArrayLike) -> FloatArray:
    """Rotation of a goal quaternion, refusing non-finite or non-unit input."""
    q = np.asarray(q_wxyz, dtype=float)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise ValueError(f"goal orientation must be 4 finite numbers (w, x, y, z), got {q.tolist()}")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise ValueError(f"goal orientation must be a unit quaternion: |q| = {norm:.6g}, "
                         f"allowed 1 +/- {QUATERNION_NORM_TOLERANCE}")
    return rotation_from_quaternion(q / norm)


def goal_violation(position_m: ArrayLike, rotation: ArrayLike, limits: DecisionLimits) -> str | None:
    """Why a goal is outside the admissible set, or None when it is admissible."""
    p = np.asarray(position_m, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        return f"goal position must be 3 finite numbers [m], got {np.asarray(position_m).tolist()}"
    R = np.asarray(rotation, dtype=float)
    tilt_cos = float(R[2, 2])  # e3' R e3
    low, high = limits.tilt_cos_band
    if not low <= tilt_cos <= high:
        return (f"goal attitude tilt e3'Re3 = {tilt_cos:.4f} is outside the tilt band "
                f"[{low}, {high}] (tilt {math.degrees(math.acos(min(1.0, tilt_cos))):.1f} deg)")
    for axis, name in enumerate("xyz"):
        lo, hi = limits.workspace_min_m[axis], limits.workspace_max_m[axis]
        if not lo <= p[axis] <= hi:
            return f"goal position {name} = {p[axis]:.3f} m is outside the workspace [{lo}, {hi}] m"
    for index, obstacle in enumerate(limits.obstacles):
        clearance = float(np.linalg.norm(p - np.asarray(obstacle.center_m))) - obstacle.radius_m
        if clearance < limits.obstacle_margin_m:
            return (f"goal position is {clearance:.3f} m from the surface of obstacles[{index}] "
                    f"(radius {obstacle.radius_m} m); needs at least {limits.obstacle_margin_m} m")
    return None


@dataclass(frozen=True)
class Outcome:
    """Answer to an operator request."""

    accepted: bool
    reason: str


@dataclass
class DecisionLogic:
    """Flight-mode machine and the reference it publishes.

    The ground pose (where the load rests in IDLE) is taken from the first
    measured state; take-off climbs ``takeoff_height_m`` above it keeping
    the ground attitude, landing descends back to it.
    """

    limits: DecisionLimits
    mode: FlightMode = FlightMode.IDLE
    goal_position_m: FloatArray | None = None
    goal_rotation: FloatArray | None = None
    ground_position_m: FloatArray | None = None
    ground_rotation: FloatArray | None = None
    hold_position_m: FloatArray | None = None
    hold_rotation: FloatArray | None = None
    landing_position_m: FloatArray | None = None
    goal_sequence: int = 0
    last_state: LoadState | None = field(default=None, repr=False)
    offline_vehicles: frozenset[int] = frozenset()
    offline_since_s: float | None = None

    # ----------------------------------------------------------------- inputs
    def update_state(self, state: LoadState) -> FlightMode:
        """Feed a measured load state; returns the mode after automatic transitions."""
        self.last_state = state
        if self.ground_position_m is None:
            self.ground_position_m = np.array(state.position_m)
            self.ground_rotation = np.array(state.rotation)
        if self.mode == FlightMode.TAKEOFF and self._at(self._takeoff_pose(), state):
            # Without a goal there is nothing to fly to: hover where take-off ended.
            if self.goal_position_m is None:
                self._enter_hold(state)
                self.mode = FlightMode.HOLD
            else:
                self.mode = FlightMode.FLIGHT
        elif self.mode == FlightMode.LANDING and self._landed(state):
            self.mode = FlightMode.IDLE
        return self.mode

    def request_mode(self, requested: FlightMode | int) -> Outcome:
        """Operator's mode switch (the set_mode service)."""
        try:
            target = FlightMode(int(requested))
        except ValueError:
            return Outcome(False, f"unknown mode {requested!r}; known: "
                                  + ", ".join(f"{m.value}={m.name}" for m in FlightMode))
        if target == self.mode:
            return Outcome(True, f"already in {target.name}")
        if target not in ALLOWED_REQUESTS[self.mode]:
            allowed = ", ".join(sorted(m.name for m in ALLOWED_REQUESTS[self.mode])) or "none"
            return Outcome(False, f"{self.mode.name} -> {target.name} is not allowed (from {self.mode.name}: {allowed})")
        if self.last_state is None:
            return Outcome(False, "no load state received yet")
        if target in (FlightMode.TAKEOFF, FlightMode.FLIGHT) and self.offline_vehicles:
            return Outcome(False, f"vehicles {sorted(self.offline_vehicles)} offline: no {target.name}")
        if target == FlightMode.FLIGHT and self.goal_position_m is None:
            return Outcome(False, "no goal set: send a goal_pose before switching to FLIGHT")
        if target == FlightMode.HOLD:
            self._enter_hold(self.last_state)
        if target == FlightMode.LANDING:
            # Land where the load is (a pilot's "land here"), at ground height.
            assert self.ground_position_m is not None
            self.landing_position_m = np.array([self.last_state.position_m[0], self.last_state.position_m[1],
                                                self.ground_position_m[2]])
        previous = self.mode
        self.mode = target
        return Outcome(True, f"{previous.name} -> {target.name}")

    def update_link(self, offline: frozenset[int], now_s: float) -> Outcome | None:
        """The vehicles the link marks offline at ``now_s`` [s]; returns the automatic transition, if any.

        Airborne (TAKEOFF, FLIGHT) with one offline: HOLD where the load is. In HOLD with one offline for
        ``offline_hold_s``: LANDING where the load is. A vehicle back online leaves the mode as it is: the
        operator decides whether to fly on.
        """
        self.offline_vehicles = frozenset(int(v) for v in offline)
        if not self.offline_vehicles:
            self.offline_since_s = None
            return None
        if self.offline_since_s is None:
            self.offline_since_s = now_s
        names = sorted(self.offline_vehicles)
        if self.mode in (FlightMode.TAKEOFF, FlightMode.FLIGHT) and self.last_state is not None:
            previous, self.mode = self.mode, FlightMode.HOLD
            self._enter_hold(self.last_state)
            return Outcome(True, f"{previous.name} -> HOLD (automatic): vehicles {names} offline")
        if self.mode == FlightMode.HOLD and now_s - self.offline_since_s >= self.limits.offline_hold_s:
            outcome = self.request_mode(FlightMode.LANDING)
            return Outcome(True, f"{outcome.reason} (automatic): vehicles {names} offline for "
                                 f"{now_s - self.offline_since_s:.2f} s")
        return None

    def set_goal(self, position_m: ArrayLike, rotation: ArrayLike) -> Outcome:
        """Operator's goal pose; refused (goal unchanged) when not admissible."""
        try:
            R = project_to_so3(np.asarray(rotation, dtype=float))
        except (ValueError, np.linalg.LinAlgError) as error:
            return Outcome(False, f"goal orientation is not a rotation: {error}")
        reason = goal_violation(position_m, R, self.limits)
        if reason is not None:
            return Outcome(False, reason)
        self.goal_position_m = np.array(position_m, dtype=float)
        self.goal_rotation = R
        self.goal_sequence += 1
        return Outcome(True, f"goal {self.goal_sequence} accepted")

    def joystick(self, axes: ArrayLike, dt_s: float) -> Outcome:
        """Move the goal with the sticks: axes = (x, y, z, yaw) in [-1, 1].

        Only in FLIGHT, and only when a goal exists; the moved goal passes the
        same admissibility test as a goal pose (otherwise it is not applied).
        """
        sticks = np.asarray(axes, dtype=float)
        if sticks.shape != (4,) or not np.all(np.isfinite(sticks)):
            return Outcome(False, f"joystick axes must be 4 finite numbers, got {sticks.tolist()}")
        if not math.isfinite(dt_s) or dt_s <= 0.0:
            return Outcome(False, f"joystick dt_s must be > 0, got {dt_s}")
        if self.mode != FlightMode.FLIGHT or self.goal_position_m is None or self.goal_rotation is None:
            return Outcome(False, "the joystick moves the goal only in FLIGHT with a goal set")
        sticks = np.clip(sticks, -1.0, 1.0)
        sticks[np.abs(sticks) < self.limits.joystick_deadband] = 0.0
        if not np.any(sticks):
            return Outcome(True, "sticks centred")
        position = self.goal_position_m + self.limits.joystick_max_speed_m_s * dt_s * sticks[:3]
        yaw = self.limits.joystick_max_yaw_rate_rad_s * dt_s * sticks[3]
        # Yaw about the world vertical keeps the tilt e3'Re3 unchanged.
        rotation = exp_so3(yaw * E3) @ self.goal_rotation
        return self.set_goal(position, rotation)

    # ---------------------------------------------------------------- outputs
    def reference(self) -> LoadReference | None:
        """The reference for the current mode, or None before any state arrived."""
        if self.last_state is None or self.ground_position_m is None:
            return None
        if self.mode == FlightMode.IDLE:
            position, rotation = self.ground_position_m, self.ground_rotation
        elif self.mode == FlightMode.TAKEOFF:
            position, rotation = self._takeoff_pose()
            position = self._vertical_lead(position)
        elif self.mode == FlightMode.FLIGHT:
            position, rotation = self.goal_position_m, self.goal_rotation
        elif self.mode == FlightMode.HOLD:
            position, rotation = self.hold_position_m, self.hold_rotation
        else:
            position, rotation = self._landing_pose()
            position = self._vertical_lead(position)
        return LoadReference(position_m=position, rotation=rotation, mode=self.mode.reference_mode)

    # ---------------------------------------------------------------- helpers
    def _takeoff_pose(self) -> tuple[FloatArray, FloatArray]:
        assert self.ground_position_m is not None and self.ground_rotation is not None
        return self.ground_position_m - self.limits.takeoff_height_m * E3, self.ground_rotation

    def _landing_pose(self) -> tuple[FloatArray, FloatArray]:
        assert self.ground_position_m is not None and self.ground_rotation is not None
        position = self.ground_position_m if self.landing_position_m is None else self.landing_position_m
        return position, self.ground_rotation

    def _vertical_lead(self, target_m: FloatArray) -> FloatArray:
        """The target with its height at most ``vertical_lead_m`` from the measured height."""
        assert self.last_state is not None
        z_m = float(self.last_state.position_m[2])
        lead = self.limits.vertical_lead_m
        position = np.array(target_m, dtype=float)
        position[2] = z_m + float(np.clip(position[2] - z_m, -lead, lead))
        return position

    def _enter_hold(self, state: LoadState) -> None:
        self.hold_position_m = np.array(state.position_m)
        self.hold_rotation = np.array(state.rotation)

    def _landed(self, state: LoadState) -> bool:
        """At ground height and at rest, wherever it touched down (a landing detector).

        The horizontal position and the attitude are not required: once on the
        ground the load cannot correct them, and waiting for them would keep
        the vehicles lifting against the ground forever.
        """
        assert self.ground_position_m is not None
        height_error_m = abs(float(state.position_m[2] - self.ground_position_m[2]))
        return (height_error_m <= self.limits.position_tolerance_m
                and float(np.linalg.norm(state.velocity_m_s)) <= self.limits.landed_speed_m_s)

    def _at(self, pose: tuple[FloatArray, FloatArray], state: LoadState) -> bool:
        position, rotation = pose
        position_error = float(np.linalg.norm(state.position_m - position))
        attitude_error = float(np.linalg.norm(log_so3(rotation.T @ state.rotation)))
        speed = float(np.linalg.norm(state.velocity_m_s))
        return (position_error <= self.limits.position_tolerance_m
                and attitude_error <= self.limits.attitude_tolerance_rad
                and speed <= self.limits.landed_speed_m_s)

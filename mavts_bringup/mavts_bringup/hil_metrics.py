"""Metrics of a HIL run from its recording (a rosbag2 bag, MCAP storage) and its CAN log (candump).

ROS-free: the bag is decoded with mcap-ros2-support's dynamic decoder from
the schemas in its MCAP (:func:`mavts_bringup.bag.iter_decoded`), so no message package is imported. The keys follow
the offline simulator's ``metrics.json`` (:mod:`mavts_plant.study.metrics`) where
they apply; the HIL adds ``link``, ``latency_ms``, ``setpoints`` and the run's
identity. Definitions (docs/hil.md):

* phases come from the decision's ``reference`` (its mode): *airborne* from
  the first TAKEOFF to the IDLE after LANDING, *goal phase* from the first
  FLIGHT to the LANDING request;
* ``final_position_error_m`` / ``final_attitude_error_rad``: max over the last
  ``settle_window_s`` of the goal phase of ||p0 - p_goal|| and ||log(R_goal^T R0)||;
* ``constraints``: the margins of :func:`mavts_plant.monitors.constraint_margins`
  over the airborne phase (load state with the latest vehicle state);
* ``latency_ms``: for every control tick on the bus, time of its last setpoint
  frame minus the ``load_state_stamp`` of the VehicleSetpointArray it carries
  (the newest one stamped before the TICK frame; ticks whose message the
  recorder missed are left out);
* ``setpoints``: rate of TICK frames on the bus and jitter = |dt - median dt| (p99);
* the tubes and Remark 2's input set as offline (:func:`tube_excursions`): attitude, velocity
  and rate ratios from ``load/state`` against ``controller/nominal`` (knots interpolated like
  the position's) and its tube; ``wrench_outside_admissible_*`` from the U_w margins of
  ``controller/status`` (so over its samples at ``status_rate_hz``, each the latest feedback tick).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np
from mavts_controller.so3 import exp_so3, log_so3
from mavts_plant.monitors import ConstraintLimits, constraint_margins, obstacle_clearance_m, wrench_outside

from mavts_bringup.bag import iter_decoded

METRICS_VERSION = 1
MODE_IDLE, MODE_TAKEOFF, MODE_FLIGHT, MODE_HOLD, MODE_LANDING = 0, 1, 2, 3, 4
FAILSAFE_BIT = 2  # mavts_msgs/VehicleTelemetry STATUS_FAILSAFE
TICK_CAN_ID = (2 << 4) | 15  # Swarmlink TICK to the broadcast node (mavts_swarmlink.protocol)
SETPOINT_KINDS = (3, 4)  # SP_ATT, SP_RATE
_CANDUMP_LINE = re.compile(r"^\((\d+\.\d+)\)\s+(\S+)\s+([0-9A-Fa-f]+)#([0-9A-Fa-fR]*)")
WRENCH_MARGINS = ("input_force_horizontal", "input_force_vertical", "input_torque")  # ControllerStatus.margins
WRENCH_TOLERANCE = 1e-9  # u_0,d counts as outside U_w beyond this [N, N m], as offline
LINK_COUNTER_PREFIX = "frames_"  # LinkHealth counters by outcome: frames_ok, frames_corrupt, frames_stale, ...


def _stamp_s(stamp: Any) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def rotations_from_quaternions(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) in (w, x, y, z) order (normalised first)."""
    q = np.asarray(q_wxyz, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def _quat(o: Any) -> list[float]:
    return [o.w, o.x, o.y, o.z]


def _vec(v: Any) -> list[float]:
    return [v.x, v.y, v.z]


@dataclass(frozen=True)
class HilSeries:
    """Time series of a run [s: wall clock, seconds since the epoch, like the ROS stamps]."""

    state_t_s: np.ndarray
    position_m: np.ndarray           # (T, 3) system COM p0 [m; {E}]
    rotation: np.ndarray             # (T, 3, 3) R0
    angular_velocity_rad_s: np.ndarray  # (T, 3) omega0 [{F_l}]
    ref_t_s: np.ndarray
    ref_mode: np.ndarray             # FlightMode values
    status_t_s: np.ndarray
    solve_time_s: np.ndarray
    fallback: np.ndarray
    solve_success: np.ndarray
    mpc_solves: int
    mpc_failures: int
    nominal_t_s: np.ndarray
    nominal_dt_s: np.ndarray
    nominal_position_m: list[np.ndarray]  # per message: (N+1, 3)
    tube_position_m: np.ndarray
    vehicle_t_s: np.ndarray
    vehicle_rotation: np.ndarray     # (T_v, n, 3, 3) R_i
    vehicle_thrust_N: np.ndarray     # (T_v, n) actual thrust
    vehicle_status: np.ndarray       # (T_b, n) status bits (bus telemetry where recorded)
    vehicle_bus_t_s: np.ndarray      # (T_b,) receive times of vehicle_status
    setpoint_t_s: np.ndarray         # header stamps of controller/setpoints
    setpoint_load_stamp_s: np.ndarray
    setpoint_tick: np.ndarray
    setpoint_thrust_N: np.ndarray    # (T_s, n) commanded thrust
    link_t_s: np.ndarray
    link_online: np.ndarray          # vehicles online per message
    link_total: np.ndarray           # vehicles listed per message
    link_last: list[dict[str, Any]]  # counters of the last message, per node
    # for the tubes other than the position's (None: not in the recording)
    velocity_m_s: np.ndarray | None = None          # (T, 3) v0 [m/s; {E}]
    nominal_rotation: list[np.ndarray] | None = None  # per message: (N+1, 3, 3) R_bar0
    nominal_velocity_m_s: list[np.ndarray] | None = None  # per message: (N+1, 3) v_bar0 [m/s; {E}]
    nominal_angular_velocity_rad_s: list[np.ndarray] | None = None  # per message: (N+1, 3) [rad/s; {F_l}]
    tube_radii: np.ndarray | None = None            # (K, 3) per message: L_R, velocity [m/s], rate [rad/s]
    status_wrench_margin: np.ndarray | None = None  # (S, 3) U_w margins of u_0,d: horizontal, vertical [N], torque

    @property
    def t0_s(self) -> float:
        return float(self.state_t_s[0]) if self.state_t_s.size else 0.0


def read_recording(path: str | Path, namespace: str = "/mavts") -> HilSeries:
    """Decode the topics the metrics need from the recorder's bag directory ``path``."""
    ns = namespace.rstrip("/")
    wanted = {f"{ns}/{t}": t for t in ("load/state", "reference", "controller/status", "controller/nominal",
                                        "plant/vehicle_states", "vehicles/telemetry", "controller/setpoints",
                                        "swarmlink/link_health")}
    rows: dict[str, list[Any]] = {t: [] for t in wanted.values()}
    for topic, log_ns, _publish_ns, decoded in iter_decoded(path, wanted):
        rows[wanted[topic]].append((log_ns * 1e-9, decoded))
    return _series(rows)


def _array(values: Iterable[Any], shape_tail: tuple[int, ...] = ()) -> np.ndarray:
    values = list(values)
    return np.array(values, dtype=float).reshape((len(values),) + shape_tail)


def _series(rows: dict[str, list[Any]]) -> HilSeries:
    states = [m for _, m in rows["load/state"]]
    refs = rows["reference"]
    status = [m for _, m in rows["controller/status"]]
    nominal = [m for _, m in rows["controller/nominal"]]
    # The plant's own vehicle states are exact; the bus telemetry is what the load computer sees.
    vehicles = [m for _, m in (rows["plant/vehicle_states"] or rows["vehicles/telemetry"])]
    bus_rows = rows["vehicles/telemetry"] or rows["plant/vehicle_states"]
    n = max((len(m.vehicles) for m in vehicles), default=0)
    vehicles = [m for m in vehicles if len(m.vehicles) == n]
    bus_rows = [(t, m) for t, m in bus_rows if len(m.vehicles) == n]
    bus_vehicles = [m for _, m in bus_rows]
    setpoints = [m for _, m in rows["controller/setpoints"] if len(m.setpoints) == n]
    links = rows["swarmlink/link_health"]
    last_link = links[-1][1].nodes if links else []
    return HilSeries(
        state_t_s=_array(_stamp_s(m.header.stamp) for m in states),
        position_m=_array((_vec(m.pose.position) for m in states), (3,)),
        rotation=rotations_from_quaternions(_array((_quat(m.pose.orientation) for m in states), (4,)))
        if states else np.zeros((0, 3, 3)),
        angular_velocity_rad_s=_array((_vec(m.angular_velocity) for m in states), (3,)),
        ref_t_s=_array(t for t, _ in refs), ref_mode=np.array([m.mode.mode for _, m in refs], dtype=int),
        status_t_s=_array(_stamp_s(m.header.stamp) for m in status),
        solve_time_s=_array(m.solve_time_s for m in status), fallback=np.array([m.fallback for m in status], int),
        solve_success=np.array([bool(m.solve_success) for m in status], dtype=bool),
        mpc_solves=int(status[-1].mpc_solves) if status else 0,
        mpc_failures=int(status[-1].mpc_failures) if status else 0,
        nominal_t_s=_array(_stamp_s(m.header.stamp) for m in nominal),
        nominal_dt_s=_array(m.sample_time_s for m in nominal),
        nominal_position_m=[_array((_vec(p.position) for p in m.poses), (3,)) for m in nominal],
        tube_position_m=_array(m.tube.position_m for m in nominal),
        vehicle_t_s=_array(_stamp_s(m.header.stamp) for m in vehicles),
        vehicle_rotation=rotations_from_quaternions(_array(([_quat(v.attitude) for v in m.vehicles]
                                                             for m in vehicles), (n, 4)))
        if vehicles else np.zeros((0, n, 3, 3)),
        vehicle_thrust_N=_array(([v.thrust_n for v in m.vehicles] for m in vehicles), (n,)),
        vehicle_status=np.array([[v.status for v in m.vehicles] for m in bus_vehicles], dtype=int).reshape(
            len(bus_vehicles), n),
        vehicle_bus_t_s=_array(t for t, _ in bus_rows),  # receive time: the bus side may not stamp
        setpoint_t_s=_array(_stamp_s(m.header.stamp) for m in setpoints),
        setpoint_load_stamp_s=_array(_stamp_s(m.load_state_stamp) for m in setpoints),
        setpoint_tick=np.array([m.tick for m in setpoints], dtype=np.int64),
        setpoint_thrust_N=_array(([s.thrust_n for s in m.setpoints] for m in setpoints), (n,)),
        link_t_s=_array(t for t, _ in links),
        link_online=np.array([sum(bool(x.online) for x in m.nodes if x.node_id >= 1) for _, m in links], int),
        link_total=np.array([sum(1 for x in m.nodes if x.node_id >= 1) for _, m in links], int),
        link_last=[{"node_id": int(x.node_id), "online": bool(x.online),
                    **{k: int(getattr(x, k)) for k in dir(x) if k.startswith(LINK_COUNTER_PREFIX)}}
                   for x in last_link],
        velocity_m_s=_array((_vec(m.linear_velocity) for m in states), (3,)),
        nominal_rotation=[rotations_from_quaternions(_array((_quat(p.orientation) for p in m.poses), (4,)))
                          for m in nominal],
        nominal_velocity_m_s=[_array((_vec(v) for v in m.linear_velocities), (3,)) for m in nominal],
        nominal_angular_velocity_rad_s=[_array((_vec(w) for w in m.angular_velocities), (3,)) for m in nominal],
        tube_radii=_array(([m.tube.attitude_error, m.tube.velocity_m_s, m.tube.angular_velocity_rad_s]
                           for m in nominal), (3,)),
        status_wrench_margin=_array(([{x.name: x.margin for x in m.margins}.get(k, np.nan) for k in WRENCH_MARGINS]
                                     for m in status), (3,)),
    )


@dataclass(frozen=True)
class CanTrace:
    """Frames of a candump log: time [s, wall clock], arbitration id, data bytes."""

    t_s: np.ndarray
    can_id: np.ndarray
    data: list[bytes]
    unreadable_lines: int


def read_can_log(path: str | Path) -> CanTrace:
    """Parse a candump ``-L`` log: ``(1700000000.123456) vcan0 123#DEADBEEF`` per frame."""
    times, ids, data, bad = [], [], [], 0
    with open(path, encoding="ascii", errors="replace") as stream:
        for line in stream:
            match = _CANDUMP_LINE.match(line)
            if match is None:
                bad += bool(line.strip())
                continue
            payload = match.group(4)
            times.append(float(match.group(1)))
            ids.append(int(match.group(3), 16))
            data.append(b"" if payload.startswith("R") else bytes.fromhex(payload))
    return CanTrace(np.array(times), np.array(ids, dtype=np.int64), data, bad)


def tick_times(trace: CanTrace) -> tuple[np.ndarray, np.ndarray]:
    """(TICK frame times, time of the last setpoint frame of each tick) [s]."""
    is_tick = trace.can_id == TICK_CAN_ID
    is_setpoint = np.isin(trace.can_id >> 4, SETPOINT_KINDS)
    starts = trace.t_s[is_tick]
    ends = starts.copy()
    index_of_tick = np.cumsum(is_tick) - 1  # which tick each frame belongs to
    for i in np.nonzero(is_setpoint & (index_of_tick >= 0))[0]:
        k = index_of_tick[i]
        ends[k] = max(ends[k], trace.t_s[i])
    return starts, ends


def latency_samples_ms(series: HilSeries, trace: CanTrace, split: bool = False) -> np.ndarray:
    """Load-state stamp -> last setpoint frame on the bus, per tick [ms] (see module docstring).

    With ``split`` returns (2, k): the controller's part (setpoint header stamp - load-state
    stamp) and the link's part (last frame on the bus - setpoint header stamp).
    """
    starts, ends = tick_times(trace)
    if not starts.size or not series.setpoint_t_s.size:
        return np.zeros((2, 0)) if split else np.zeros(0)
    order = np.argsort(series.setpoint_t_s)
    header, stamp, tick = series.setpoint_t_s[order], series.setpoint_load_stamp_s[order], series.setpoint_tick[order]
    k = np.searchsorted(header, starts, side="right") - 1
    # Keep ticks whose matched message is followed in the recording by the next tick number,
    # so a message the recorder missed cannot pose as an old one.
    valid = (k >= 0) & (k < header.size - 1)
    valid[valid] &= tick[k[valid] + 1] == tick[k[valid]] + 1
    if split:
        return np.stack([header[k[valid]] - stamp[k[valid]], ends[valid] - header[k[valid]]]) * 1e3
    return (ends[valid] - stamp[k[valid]]) * 1e3


def setpoint_timing(trace: CanTrace, window_s: tuple[float, float] | None = None) -> dict[str, float | None]:
    """Rate [Hz] of TICK frames and jitter p99 [ms] = p99 of |dt - median dt| in ``window_s``."""
    starts, _ = tick_times(trace)
    if window_s is not None:
        starts = starts[(starts >= window_s[0]) & (starts <= window_s[1])]
    if starts.size < 3:
        return {"rate_hz": None, "jitter_p99_ms": None, "ticks": int(starts.size)}
    dt = np.diff(starts)
    return {"rate_hz": float((starts.size - 1) / (starts[-1] - starts[0])),
            "jitter_p99_ms": float(np.percentile(np.abs(dt - np.median(dt)), 99) * 1e3),
            "max_gap_ms": float(dt.max() * 1e3), "ticks": int(starts.size)}


def _first_time(series: HilSeries, mode: int, after_s: float = -np.inf) -> float | None:
    hit = np.nonzero((series.ref_mode == mode) & (series.ref_t_s >= after_s))[0]
    return float(series.ref_t_s[hit[0]]) if hit.size else None


def phases(series: HilSeries) -> dict[str, float | None]:
    """Times [s, wall clock] of the phase boundaries seen in ``reference``."""
    takeoff = _first_time(series, MODE_TAKEOFF)
    flight = _first_time(series, MODE_FLIGHT, takeoff if takeoff is not None else -np.inf)
    landing = _first_time(series, MODE_LANDING, flight if flight is not None else -np.inf)
    idle = _first_time(series, MODE_IDLE, landing) if landing is not None else None
    return {"takeoff": takeoff, "flight": flight, "landing": landing, "idle": idle}


def _percentiles(values_ms: np.ndarray) -> dict[str, float | None]:
    values_ms = values_ms[np.isfinite(values_ms)]
    if not values_ms.size:
        return {"median": None, "p99": None, "max": None, "samples": 0}
    return {"median": float(np.median(values_ms)), "p99": float(np.percentile(values_ms, 99)),
            "max": float(values_ms.max()), "samples": int(values_ms.size)}


def _nominal_at(series: HilSeries, t: float) -> tuple[int, int, int, float] | None:
    """(message k, knots lo, hi, fraction) of the nominal in force at ``t`` (None: none, or past its horizon)."""
    k = int(np.searchsorted(series.nominal_t_s, t, side="right")) - 1
    if k < 0:
        return None
    n_knots, dt = series.nominal_position_m[k].shape[0], series.nominal_dt_s[k]
    j = (t - series.nominal_t_s[k]) / dt if dt > 0 else 0.0
    if n_knots == 0 or j > n_knots - 1:
        return None
    lo = int(np.floor(j))
    return k, lo, min(lo + 1, n_knots - 1), j - lo


def tube_ratios(series: HilSeries, mask: np.ndarray) -> np.ndarray:
    """||p0 - p_bar(t)|| / position tube radius for the state samples in ``mask`` (p_bar interpolated)."""
    out = []
    for t, p in zip(series.state_t_s[mask], series.position_m[mask]):
        at = _nominal_at(series, float(t))
        if at is None or not series.tube_position_m[at[0]] > 0.0:
            continue
        k, lo, hi, f = at
        path = series.nominal_position_m[k]
        nominal = path[lo] + f * (path[hi] - path[lo])
        out.append(np.linalg.norm(p - nominal) / series.tube_position_m[k])
    return np.array(out)


def tube_excursions(series: HilSeries, mask: np.ndarray, status_mask: np.ndarray) -> dict[str, Any]:
    """The keys of ``mavts_plant.study.metrics.tube_excursions`` from a recording (module docstring).

    The nominal between knots: positions and velocities linear, R_bar0 = R_lo exp(f log(R_lo^T R_hi)).
    """
    keys = ("max_attitude_tube_excursion_ratio", "max_velocity_tube_excursion_ratio",
            "max_angular_velocity_tube_excursion_ratio")
    result: dict[str, Any] = dict.fromkeys(keys + ("wrench_outside_admissible_fraction",
                                                   "max_wrench_outside_admissible"))
    if series.nominal_rotation is not None and series.tube_radii is not None and series.velocity_m_s is not None:
        ratios: list[tuple[float, float, float]] = []
        for i in np.nonzero(mask)[0]:
            at = _nominal_at(series, float(series.state_t_s[i]))
            if at is None or not np.all(series.tube_radii[at[0]] > 0.0):
                continue
            k, lo, hi, f = at
            Rs, vs, ws = series.nominal_rotation[k], series.nominal_velocity_m_s[k], \
                series.nominal_angular_velocity_rad_s[k]
            R_bar = Rs[lo] @ exp_so3(f * log_so3(Rs[lo].T @ Rs[hi]))
            v_bar, w_bar = vs[lo] + f * (vs[hi] - vs[lo]), ws[lo] + f * (ws[hi] - ws[lo])
            R0 = series.rotation[i]
            L_R, v_tube, w_tube = series.tube_radii[k]
            ratios.append((float(_angle_rad(R_bar.T @ R0)) / float(np.arcsin(min(L_R, 1.0))),
                           float(np.linalg.norm(series.velocity_m_s[i] - v_bar)) / v_tube,
                           float(np.linalg.norm(series.angular_velocity_rad_s[i] - R0.T @ R_bar @ w_bar)) / w_tube))
        if ratios:
            result.update(zip(keys, (float(x) for x in np.max(ratios, axis=0))))
    if series.status_wrench_margin is not None and status_mask.any():
        force, torque = wrench_outside(series.status_wrench_margin[status_mask])
        seen = np.isfinite(force)
        if seen.any():
            outside = (force[seen] > WRENCH_TOLERANCE) | (torque[seen] > WRENCH_TOLERANCE)
            result["wrench_outside_admissible_fraction"] = float(outside.mean())
            result["max_wrench_outside_admissible"] = {"force_N": float(force[seen].max()),
                                                       "torque_Nm": float(torque[seen].max())}
    return result


def _angle_rad(R_rel: np.ndarray) -> np.ndarray:
    return np.arccos(np.clip(0.5 * (np.trace(R_rel, axis1=-2, axis2=-1) - 1.0), -1.0, 1.0))


@dataclass(frozen=True)
class HilTargets:
    """What the run is judged against: goal, tolerances, obstacles and constraint limits."""

    goal_position_m: np.ndarray
    goal_rotation: np.ndarray
    position_tolerance_m: float
    attitude_tolerance_rad: float
    settle_window_s: float
    obstacle_centres_m: np.ndarray   # (k, 3)
    obstacle_radii_m: np.ndarray     # (k,)
    limits: ConstraintLimits


def compute_hil_metrics(series: HilSeries, trace: CanTrace | None, targets: HilTargets) -> dict[str, Any]:
    """The metrics dictionary (JSON-ready) of a HIL run; see the module docstring."""
    if series.state_t_s.size == 0:
        raise ValueError("the recording holds no load/state samples")
    ph = phases(series)
    t = series.state_t_s
    air_lo = ph["takeoff"] if ph["takeoff"] is not None else t[0]
    air_hi = ph["idle"] if ph["idle"] is not None else t[-1]
    airborne = (t >= air_lo) & (t <= air_hi)
    goal_lo, goal_hi = ph["flight"], ph["landing"] if ph["landing"] is not None else t[-1]
    in_goal = (t >= goal_lo) & (t <= goal_hi) if goal_lo is not None else np.zeros_like(t, dtype=bool)
    pos_err = np.linalg.norm(series.position_m - targets.goal_position_m, axis=1)
    att_err = _angle_rad(np.einsum("ji,tjk->tik", targets.goal_rotation, series.rotation))
    finite = bool(np.all(np.isfinite(series.position_m)))
    if in_goal.any():
        window = in_goal & (t >= t[in_goal][-1] - targets.settle_window_s)
        final_pos, final_att = float(pos_err[window].max()), float(att_err[window].max())
        start = series.position_m[in_goal][0]
        span = np.linalg.norm(start - targets.goal_position_m)
        moved = series.position_m[in_goal] - targets.goal_position_m
        overshoot = float(max(0.0, np.max(-moved @ ((start - targets.goal_position_m) / span)))) if span > 1e-6 \
            else float(pos_err[in_goal].max())
    else:
        final_pos = final_att = overshoot = None
    reached = final_pos is not None and final_pos <= targets.position_tolerance_m and \
        final_att <= targets.attitude_tolerance_rad

    constraints: dict[str, Any] = {}
    if series.vehicle_t_s.size and airborne.any():
        k = np.clip(np.searchsorted(series.vehicle_t_s, t[airborne], side="right") - 1, 0, None)
        ks = np.clip(np.searchsorted(series.setpoint_t_s, t[airborne], side="right") - 1, 0, None)
        thrust_cmd = series.setpoint_thrust_N[ks] if series.setpoint_t_s.size else series.vehicle_thrust_N[k]
        margins = constraint_margins(targets.limits, series.rotation[airborne], series.vehicle_rotation[k],
                                     series.angular_velocity_rad_s[airborne], thrust_cmd, series.vehicle_thrust_N[k])
        constraints = {name: {"min_margin": float(m.min()), "violated": bool(m.min() < 0.0)}
                       for name, m in margins.items()}
    clearance = None
    if targets.obstacle_radii_m.size and airborne.any():
        clearance = float(obstacle_clearance_m(series.position_m[airborne], targets.obstacle_centres_m,
                                               targets.obstacle_radii_m).min())
    ratios = tube_ratios(series, airborne)
    solve_ms = series.solve_time_s * 1e3
    in_failsafe = ((series.vehicle_status & FAILSAFE_BIT) > 0).astype(int)
    entries = np.diff(in_failsafe, axis=0) > 0  # (T-1, n) rising edges
    entry_t = series.vehicle_bus_t_s[1:]
    failsafes = int(entries[(entry_t >= air_lo) & (entry_t <= air_hi)].sum()) if entries.size else 0
    failsafes_total = int(entries.sum()) if entries.size else 0
    link_air = (series.link_t_s >= air_lo) & (series.link_t_s <= air_hi)
    counters = sorted({k for n in series.link_last for k in n if k.startswith(LINK_COUNTER_PREFIX)})
    totals = {k[len(LINK_COUNTER_PREFIX):]: int(sum(n.get(k, 0) for n in series.link_last)) for k in counters}
    timing = setpoint_timing(trace, (air_lo, air_hi)) if trace is not None else {}
    latency = latency_samples_ms(series, trace) if trace is not None else np.zeros(0)
    parts = latency_samples_ms(series, trace, split=True) if trace is not None else np.zeros((2, 0))
    flown = float(t[airborne][-1] - t[airborne][0]) if airborne.any() else 0.0
    return {
        "metrics_version": METRICS_VERSION,
        "controller": "tube_mpc",
        "duration_s": flown,
        "stable": bool(finite and reached),
        "goal_reached": bool(reached),
        "landed": ph["idle"] is not None,
        "diverged": not finite,
        "goal_tolerances": {"position_m": targets.position_tolerance_m,
                            "attitude_rad": targets.attitude_tolerance_rad,
                            "settle_window_s": targets.settle_window_s},
        "final_position_error_m": final_pos,
        "final_attitude_error_rad": final_att,
        "min_obstacle_clearance_m": clearance,
        "max_tube_excursion_ratio": float(ratios.max()) if ratios.size else None,
        **tube_excursions(series, airborne, (series.status_t_s >= air_lo) & (series.status_t_s <= air_hi)),
        "position_overshoot_m": overshoot,
        "constraints": constraints,
        "constraints_fulfilled": bool(constraints) and not any(c["violated"] for c in constraints.values())
        and (clearance is None or clearance >= 0.0),
        "mpc": {"solves": series.mpc_solves, "failures": series.mpc_failures,
                "fallbacks": int(np.sum(series.fallback != 0)),
                "median_solve_ms": _percentiles(solve_ms)["median"], "p99_solve_ms": _percentiles(solve_ms)["p99"],
                "max_solve_ms": _percentiles(solve_ms)["max"]},
        "phases_s": {k: (None if v is None else float(v - series.t0_s)) for k, v in ph.items()},
        "link": {"frames": totals, "vehicles": int(series.link_total.max()) if series.link_total.size else 0,
                 "vehicles_online_min": int(series.link_online[link_air].min()) if link_air.any() else 0,
                 "vehicles_online_end": int(series.link_online[-1]) if series.link_online.size else 0,
                 "failsafe_entries": failsafes, "failsafe_entries_total": failsafes_total,
                 "can_frames_logged": int(trace.t_s.size) if trace is not None else 0,
                 "can_log_unreadable_lines": int(trace.unreadable_lines) if trace is not None else 0},
        "latency_ms": _percentiles(latency),
        "latency_breakdown_ms": {"controller": _percentiles(parts[0]), "link": _percentiles(parts[1])},
        "setpoints": timing,
        "obstacles": [{"center_m": c.tolist(), "radius_m": float(r)}
                      for c, r in zip(targets.obstacle_centres_m, targets.obstacle_radii_m)],
    }


def targets_for(airframe: Any, realised: Any) -> "HilTargets":
    """Goal, tolerances, obstacles and limits of a realised scenario flown with ``airframe``."""
    sc = realised.scenario
    return HilTargets(goal_position_m=realised.goal_position_m, goal_rotation=realised.goal_rotation,
                      position_tolerance_m=sc.position_tolerance_m, attitude_tolerance_rad=sc.attitude_tolerance_rad,
                      settle_window_s=sc.settle_window_s, obstacle_centres_m=realised.obstacle_centres_m,
                      obstacle_radii_m=realised.obstacle_radii_m,
                      limits=ConstraintLimits(tilt_cos_lo=sc.constraints.load_tilt_cos[0],
                                              tilt_cos_hi=sc.constraints.load_tilt_cos[1],
                                              joint_cos_min=sc.constraints.joint_cos_min,
                                              max_thrust_N=float(airframe.vehicle.max_thrust_N),
                                              angular_rate_max_rad_s=sc.constraints.angular_rate_max_rad_s))


def format_summary(m: dict[str, Any]) -> str:
    def f(value: Any, fmt: str = ".3f") -> str:
        return "n/a" if value is None else format(value, fmt)
    cons = " ".join(f"{k}={v['min_margin']:+.3f}{'!' if v['violated'] else ''}" for k, v in m["constraints"].items())
    lat, sp, link = m["latency_ms"], m["setpoints"], m["link"]
    return (f"hil {m['config']}/{m['scenario']} seed {m['seed']} on {m['can']}: {m['outcome']}, goal reached "
            f"{m['goal_reached']}, landed {m['landed']}, final |p-pd| {f(m['final_position_error_m'])} m, "
            f"|log(Rd^T R)| {f(m['final_attitude_error_rad'])} rad, clearance {f(m['min_obstacle_clearance_m'])} m, "
            f"tube ratio {f(m['max_tube_excursion_ratio'], '.2f')}\n"
            f"  margins: {cons or 'n/a'}\n"
            f"  setpoints {f(sp.get('rate_hz'), '.1f')} Hz, jitter p99 {f(sp.get('jitter_p99_ms'), '.2f')} ms; "
            f"latency median {f(lat['median'], '.2f')} ms p99 {f(lat['p99'], '.2f')} ms; link {link['frames']}, "
            f"failsafes {link['failsafe_entries']}; max node CPU {f(m['max_node_cpu_percent'], '.1f')} %")

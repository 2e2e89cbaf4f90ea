"""HIL metrics from synthetic recordings and CAN logs: latency, setpoint timing, phases, constraints."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from mavts_bringup.hil_metrics import (HilSeries, HilTargets, compute_hil_metrics, latency_samples_ms, phases,
                                       read_can_log, rotations_from_quaternions, setpoint_timing, tick_times)
from mavts_controller.so3 import exp_so3, rotation_from_quaternion
from mavts_plant.monitors import ConstraintLimits

T0_S = 1_800_000_000.0
PERIOD_S = 0.01
N_VEHICLES = 3
GOAL_M = np.array([1.0, 0.0, -1.0])
LIMITS = ConstraintLimits(tilt_cos_lo=0.95, tilt_cos_hi=1.0, joint_cos_min=0.7, max_thrust_N=30.0,
                          angular_rate_max_rad_s=1.0)


def targets(**overrides) -> HilTargets:
    base = HilTargets(goal_position_m=GOAL_M, goal_rotation=np.eye(3), position_tolerance_m=0.15,
                      attitude_tolerance_rad=0.1, settle_window_s=1.0,
                      obstacle_centres_m=np.array([[0.5, 2.0, -1.0]]), obstacle_radii_m=np.array([0.5]),
                      limits=LIMITS)
    return replace(base, **overrides)


def flight_series(seconds: float = 10.0, seed: int = 3) -> HilSeries:
    """A straight flight ground -> goal with modes TAKEOFF at 1 s, FLIGHT at 2 s, LANDING at 8 s, IDLE at 9.5 s."""
    rng = np.random.default_rng(seed)
    t = T0_S + np.arange(0.0, seconds, PERIOD_S)
    s = np.clip((t - T0_S - 2.0) / 3.0, 0.0, 1.0)[:, None]  # reaches the goal at 5 s
    position = s * GOAL_M + rng.normal(0.0, 0.01, (t.size, 3))
    R = np.repeat(np.eye(3)[None], t.size, axis=0)
    ref_t = T0_S + np.array([0.0, 1.0, 2.0, 8.0, 9.5])
    n_tel = t.size
    setpoint_t = t + 0.001
    return HilSeries(
        state_t_s=t, position_m=position, rotation=R, angular_velocity_rad_s=np.zeros((t.size, 3)),
        ref_t_s=ref_t, ref_mode=np.array([0, 1, 2, 4, 0]),
        status_t_s=t[::10], solve_time_s=np.full(t[::10].size, 0.004), fallback=np.zeros(t[::10].size, int),
        solve_success=np.ones(t[::10].size, bool), mpc_solves=t[::10].size, mpc_failures=0,
        nominal_t_s=t[::10], nominal_dt_s=np.full(t[::10].size, 0.1),
        nominal_position_m=[np.repeat(p[None], 8, axis=0) for p in position[::10]],
        tube_position_m=np.full(t[::10].size, 0.2),
        vehicle_t_s=t, vehicle_rotation=np.repeat(R[:, None], N_VEHICLES, axis=1),
        vehicle_thrust_N=np.full((n_tel, N_VEHICLES), 12.0), vehicle_status=np.ones((n_tel, N_VEHICLES), int),
        vehicle_bus_t_s=t,
        setpoint_t_s=setpoint_t, setpoint_load_stamp_s=t, setpoint_tick=np.arange(t.size),
        setpoint_thrust_N=np.full((t.size, N_VEHICLES), 12.0),
        link_t_s=t[::50], link_online=np.full(t[::50].size, 3), link_total=np.full(t[::50].size, 3),
        link_last=[{"node_id": i, "online": True, "frames_ok": 100, "frames_corrupt": i} for i in range(4)])


def write_can_log(path: Path, tick_starts_s: np.ndarray, frame_delay_s: float = 0.0005) -> None:
    lines = ["# a comment line the parser must skip\n"]
    for k, start in enumerate(tick_starts_s):
        lines.append(f"({start:.6f}) vcan0 02F#{k % 256:02X}00{k // 256 % 256:02X}00\n")
        for v in range(1, N_VEHICLES + 1):
            lines.append(f"({start + frame_delay_s * v:.6f}) vcan0 {0x30 + v:03X}#0011223344556677\n")
            lines.append(f"({start + frame_delay_s * (v + 0.5):.6f}) vcan0 {0x40 + v:03X}#0011223344556677\n")
    lines.append("(1.0) vcan0 garbage\n")
    path.write_text("".join(lines))


def test_quaternions_match_so3() -> None:
    rng = np.random.default_rng(11)
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    ours = rotations_from_quaternions(q)
    for qi, Ri in zip(q, ours):
        np.testing.assert_allclose(Ri, rotation_from_quaternion(qi), atol=1e-12)


def test_can_log_parsing_and_tick_grouping(tmp_path: Path) -> None:
    starts = T0_S + np.arange(5) * PERIOD_S
    write_can_log(tmp_path / "can.log", starts)
    trace = read_can_log(tmp_path / "can.log")
    assert trace.t_s.size == 5 * (1 + 2 * N_VEHICLES)
    assert trace.unreadable_lines == 2  # the comment and the garbage line
    tick_start, tick_end = tick_times(trace)
    np.testing.assert_allclose(tick_start, starts, atol=1e-6)
    # The last frame of a tick is SP_RATE of vehicle 3, 3.5 frame delays after the TICK.
    np.testing.assert_allclose(tick_end - tick_start, 3.5 * 0.0005, atol=2e-6)


def test_latency_is_bus_time_minus_load_state_stamp(tmp_path: Path) -> None:
    series = flight_series()
    # Ticks on the bus 2 ms after each setpoint message (3 ms after the load-state stamp) + 1.75 ms of frames.
    write_can_log(tmp_path / "can.log", series.setpoint_t_s + 0.002)
    latency = latency_samples_ms(series, read_can_log(tmp_path / "can.log"))
    assert latency.size == series.setpoint_t_s.size - 1  # the last tick has no successor to vouch for it
    np.testing.assert_allclose(latency, 1.0 + 2.0 + 1.75, atol=2e-3)
    controller, link = latency_samples_ms(series, read_can_log(tmp_path / "can.log"), split=True)
    np.testing.assert_allclose(controller, 1.0, atol=2e-3)  # setpoint stamped 1 ms after the state
    np.testing.assert_allclose(link, 2.0 + 1.75, atol=2e-3)
    np.testing.assert_allclose(controller + link, latency)


def test_latency_skips_ticks_whose_message_the_recorder_missed(tmp_path: Path) -> None:
    series = flight_series()
    write_can_log(tmp_path / "can.log", series.setpoint_t_s + 0.002)
    keep = np.ones(series.setpoint_t_s.size, bool)
    keep[100] = False  # the recorder lost message 100: tick 100 would match message 99 (10 ms older)
    lossy = replace(series, setpoint_t_s=series.setpoint_t_s[keep],
                    setpoint_load_stamp_s=series.setpoint_load_stamp_s[keep],
                    setpoint_tick=series.setpoint_tick[keep], setpoint_thrust_N=series.setpoint_thrust_N[keep])
    latency = latency_samples_ms(lossy, read_can_log(tmp_path / "can.log"))
    assert latency.max() < 5.0, "a missed message must not show up as a 10 ms latency"
    assert latency.size == series.setpoint_t_s.size - 3


def test_setpoint_timing_rate_and_jitter(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    starts = T0_S + np.arange(500) * PERIOD_S + rng.uniform(-0.0005, 0.0005, 500)
    starts[250:] += 0.004  # one late tick: a 14 ms gap, then on schedule again
    write_can_log(tmp_path / "can.log", np.sort(starts))
    timing = setpoint_timing(read_can_log(tmp_path / "can.log"))
    assert timing["rate_hz"] == pytest.approx(100.0, rel=0.01)
    assert 0.5 < timing["jitter_p99_ms"] < 1.1  # uniform +-0.5 ms per tick: |dt - 10 ms| < 1 ms
    assert timing["max_gap_ms"] == pytest.approx(14.0, abs=1.1)


def test_phases_and_final_errors() -> None:
    series = flight_series()
    ph = phases(series)
    assert (ph["takeoff"] - T0_S, ph["flight"] - T0_S, ph["landing"] - T0_S, ph["idle"] - T0_S) == \
        pytest.approx((1.0, 2.0, 8.0, 9.5))
    m = compute_hil_metrics(series, None, targets())
    assert m["goal_reached"] and m["stable"] and m["landed"]
    assert m["final_position_error_m"] < 0.06  # 1 cm noise per axis, max over 1 s
    assert m["constraints_fulfilled"]
    assert m["min_obstacle_clearance_m"] == pytest.approx(2.0 - 0.5, abs=0.1)
    assert m["max_tube_excursion_ratio"] < 1.0
    assert m["link"]["frames"] == {"corrupt": 6, "ok": 400}
    assert m["mpc"]["median_solve_ms"] == pytest.approx(4.0)


def test_goal_missed_and_violations_are_reported() -> None:
    series = flight_series()
    m = compute_hil_metrics(series, None, targets(goal_position_m=GOAL_M + np.array([0.0, 0.3, 0.0])))
    assert not m["goal_reached"] and m["final_position_error_m"] > 0.25
    tilted = exp_so3(np.array([0.5, 0.0, 0.0]))  # e3'Re3 = cos 0.5 = 0.88 < 0.95
    R = series.rotation.copy()
    R[500] = tilted
    thrust = series.vehicle_thrust_N.copy()
    thrust[600, 1] = 31.0
    status = series.vehicle_status.copy()
    status[300:320, 2] |= 2  # one failsafe entry of vehicle 3 while airborne
    status[20:30, 0] |= 2    # and one of vehicle 1 on the ground before take-off (1 s)
    bad = replace(series, rotation=R, vehicle_thrust_N=thrust, vehicle_status=status)
    m = compute_hil_metrics(bad, None, targets(obstacle_centres_m=np.array([[0.5, 0.0, -0.5]])))
    assert m["constraints"]["load_tilt"]["violated"]
    assert m["constraints"]["thrust"]["violated"] and m["constraints"]["thrust"]["min_margin"] == pytest.approx(-1.0)
    assert not m["constraints"]["angular_rate"]["violated"]
    assert m["min_obstacle_clearance_m"] < 0.0 and not m["constraints_fulfilled"]
    assert m["link"]["failsafe_entries"] == 1 and m["link"]["failsafe_entries_total"] == 2


def test_empty_recording_is_refused() -> None:
    series = flight_series()
    empty = replace(series, state_t_s=series.state_t_s[:0], position_m=series.position_m[:0],
                    rotation=series.rotation[:0], angular_velocity_rad_s=series.angular_velocity_rad_s[:0])
    with pytest.raises(ValueError, match="no load/state"):
        compute_hil_metrics(empty, None, targets())


def test_bench_figures_come_from_the_metrics_and_are_judged_against_targets() -> None:
    from mavts_bringup.bench_hil import TARGETS, figures_from_metrics
    metrics = {"setpoints": {"rate_hz": 99.9, "jitter_p99_ms": 2.5}, "latency_ms": {"median": 4.0, "p99": 16.0},
               "max_node_cpu_percent": 30.0}
    figures = figures_from_metrics(metrics)
    assert figures == {"setpoint_rate_hz": 99.9, "setpoint_jitter_p99_ms": 2.5, "latency_median_ms": 4.0,
                       "latency_p99_ms": 16.0, "max_node_cpu_percent": 30.0}
    verdicts = {name: TARGETS[name][2](value) for name, value in figures.items()}
    assert verdicts == {"setpoint_rate_hz": True, "setpoint_jitter_p99_ms": False, "latency_median_ms": True,
                        "latency_p99_ms": False, "max_node_cpu_percent": True}
    assert not TARGETS["setpoint_rate_hz"][2](99.0)


def test_repeated_bench_runs_give_medians_and_keep_every_run() -> None:
    from mavts_bringup.bench_hil import TARGETS, median_figures
    runs = [dict.fromkeys(TARGETS, 1.0), dict.fromkeys(TARGETS, 3.0), dict.fromkeys(TARGETS, 10.0)]
    runs[2]["latency_p99_ms"] = None  # a run without the figure: kept as None, left out of the median
    figures = median_figures(runs)
    assert figures["setpoint_jitter_p99_ms"]["value"] == 3.0
    assert figures["setpoint_jitter_p99_ms"]["runs"] == [1.0, 3.0, 10.0]
    assert figures["latency_p99_ms"]["value"] == 2.0 and figures["latency_p99_ms"]["runs"] == [1.0, 3.0, None]
    assert figures["latency_p99_ms"]["unit"] == "ms" and figures["latency_p99_ms"]["target"] == "<= 15"
    assert "runs" not in median_figures(runs[:1])["latency_p99_ms"]  # one run: the plain figure


def _with_tubes(series: HilSeries, load_rotation: np.ndarray | None = None,
                margins: np.ndarray | None = None) -> HilSeries:
    """``series`` with what the other tubes need: level nominal at rest, tube radii, U_w margins."""
    k = series.nominal_t_s.size
    rotation = series.rotation if load_rotation is None else load_rotation
    return replace(series, rotation=rotation, velocity_m_s=np.zeros_like(series.position_m),
                   nominal_rotation=[np.repeat(np.eye(3)[None], 8, axis=0)] * k,
                   nominal_velocity_m_s=[np.zeros((8, 3))] * k, nominal_angular_velocity_rad_s=[np.zeros((8, 3))] * k,
                   tube_radii=np.tile([0.1, 0.5, 0.4], (k, 1)),
                   status_wrench_margin=np.tile([5.0, 3.0, 1.0], (series.status_t_s.size, 1))
                   if margins is None else margins)


def test_every_tube_and_the_input_set_from_a_recording() -> None:
    series = flight_series()
    m = compute_hil_metrics(_with_tubes(series), None, targets())
    assert m["max_attitude_tube_excursion_ratio"] == pytest.approx(0.0, abs=1e-6)
    assert m["max_velocity_tube_excursion_ratio"] == 0.0 and m["max_angular_velocity_tube_excursion_ratio"] == 0.0
    assert m["wrench_outside_admissible_fraction"] == 0.0
    assert m["max_wrench_outside_admissible"] == {"force_N": 0.0, "torque_Nm": 0.0}
    # the load tilted 0.2 rad off a level nominal while airborne: twice the tube's asin(0.1)
    R = series.rotation.copy()
    R[400] = exp_so3(np.array([0.2, 0.0, 0.0]))
    margins = np.tile([5.0, 3.0, 1.0], (series.status_t_s.size, 1))
    margins[40] = [-3.0, -4.0, -0.5]  # one status sample of 100: u_0,d 5 N outside S5, 0.5 N m outside S7
    bad = compute_hil_metrics(_with_tubes(series, R, margins), None, targets())
    assert bad["max_attitude_tube_excursion_ratio"] == pytest.approx(0.2 / np.arcsin(0.1), rel=1e-6)
    airborne_status = np.sum((series.status_t_s >= T0_S + 1.0) & (series.status_t_s <= T0_S + 9.5))
    assert bad["wrench_outside_admissible_fraction"] == pytest.approx(1.0 / airborne_status)
    assert bad["max_wrench_outside_admissible"] == {"force_N": pytest.approx(5.0), "torque_Nm": pytest.approx(0.5)}


def test_a_recording_without_the_other_tubes_reports_none() -> None:
    m = compute_hil_metrics(flight_series(), None, targets())
    for key in ("max_attitude_tube_excursion_ratio", "max_velocity_tube_excursion_ratio",
                "max_angular_velocity_tube_excursion_ratio", "wrench_outside_admissible_fraction",
                "max_wrench_outside_admissible"):
        assert m[key] is None, key

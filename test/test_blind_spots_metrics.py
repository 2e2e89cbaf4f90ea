"""The offline judge of a run: runs built to violate each constraint by a known amount, and to cross the obstacle.

The run is the static balance of ``test_simulator`` (every margin known in closed form); one sample
of its series is then edited so that exactly one constraint is violated by a chosen amount, and
:func:`compute_metrics` must report that amount as the margin and the run as not fulfilling its
constraints.

The same run, edited, also pins the other judgements: a trajectory moved to a goal away from the
origin (overshoot along the approach, final error, tube ratio per sample), bounds met exactly
(binary-exact margins and tolerances, the time slacks of the settle window and of the duration).
The vehicle's attitude error, Lemma 3's window figures and the tubes of (41) are in
``test_blind_spots_metrics_tubes``, on the same run.
"""
from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
from mavts_controller.so3 import exp_so3
from mavts_controller.tube import TubeRadii
from mavts_plant.scenario import scenario_from_dict
from mavts_plant.study.metrics import VIOLATION_TOLERANCE, compute_metrics
from mavts_plant.study.simulator import SimulationResult
from test_simulator import HOVER_STILL, _hold_run


SAMPLE = 50  # t = 0.5 s, before the settle window, so the final errors stay those of the balance
TILT_BAND = HOVER_STILL["constraints"]["load_tilt_cos"]
JOINT_COS_MIN = HOVER_STILL["constraints"]["joint_cos_min"]
RATE_MAX = HOVER_STILL["constraints"]["angular_rate_max_rad_s"]
OBSTACLE = HOVER_STILL["obstacles"][0]


@pytest.fixture(scope="module")
def balance(paper_airframe) -> SimulationResult:
    return _hold_run(paper_airframe, scenario_from_dict(HOVER_STILL))


def edited(result: SimulationResult, **arrays: np.ndarray) -> SimulationResult:
    return dataclasses.replace(result, series=dataclasses.replace(result.series, **arrays))


def tilted(angle_rad: float) -> np.ndarray:
    return exp_so3(angle_rad * np.array([1.0, -1.0, 0.0]) / math.sqrt(2.0))


def load_tilt_violation(result: SimulationResult, amount: float) -> SimulationResult:
    rotation = result.series.rotation.copy()
    rotation[SAMPLE] = tilted(math.acos(TILT_BAND[0] - amount))
    vehicles = result.series.vehicle_rotation.copy()
    vehicles[SAMPLE] = rotation[SAMPLE]  # vehicles along the load: the joints stay at cos 1
    return edited(result, rotation=rotation, vehicle_rotation=vehicles)


def joint_violation(result: SimulationResult, amount: float) -> SimulationResult:
    vehicles = result.series.vehicle_rotation.copy()
    R0 = result.series.rotation[SAMPLE]
    vehicles[SAMPLE, 2] = R0 @ exp_so3([math.acos(JOINT_COS_MIN - amount), 0.0, 0.0])
    return edited(result, vehicle_rotation=vehicles)


def thrust_violation(result: SimulationResult, amount: float) -> SimulationResult:
    actual = result.series.thrust_actual_N.copy()
    actual[SAMPLE, 3] = result.max_thrust_N + amount
    return edited(result, thrust_actual_N=actual)


def rate_violation(result: SimulationResult, amount: float) -> SimulationResult:
    omega = result.series.angular_velocity_rad_s.copy()
    omega[SAMPLE] = (RATE_MAX + amount) * np.array([0.6, 0.0, 0.8])
    return edited(result, angular_velocity_rad_s=omega)


VIOLATIONS = {"load_tilt": load_tilt_violation, "joint_range": joint_violation, "thrust": thrust_violation,
              "angular_rate": rate_violation}


def test_the_balance_itself_fulfils_every_constraint(balance: SimulationResult) -> None:
    m = compute_metrics(balance)
    assert m["constraints_fulfilled"] is True
    assert not any(c["violated"] for c in m["constraints"].values())
    assert m["min_obstacle_clearance_m"] == pytest.approx(2.0, abs=1e-9)


@pytest.mark.parametrize("name", list(VIOLATIONS))
@pytest.mark.parametrize("amount", [0.3, 0.02])
def test_each_violation_is_measured_by_its_amount(balance: SimulationResult, name: str, amount: float) -> None:
    m = compute_metrics(VIOLATIONS[name](balance, amount))
    assert m["constraints"][name]["min_margin"] == pytest.approx(-amount, abs=1e-9)
    assert m["constraints"][name]["violated"] is True
    others = {k: c["violated"] for k, c in m["constraints"].items() if k != name}
    assert others == dict.fromkeys(others, False)
    assert m["constraints_fulfilled"] is False
    assert m["stable"] is True, "a constraint violation before the settle window leaves the final errors alone"


@pytest.mark.parametrize("name", ["thrust", "angular_rate"])
def test_the_violation_tolerance_is_its_stated_value(balance: SimulationResult, name: str) -> None:
    """5x the tolerance is a violation, a fifth of it is not (a command on its bound is on the set)."""
    over = compute_metrics(VIOLATIONS[name](balance, 5.0 * VIOLATION_TOLERANCE))
    assert over["constraints"][name]["violated"] is True and over["constraints_fulfilled"] is False
    on = compute_metrics(VIOLATIONS[name](balance, 0.2 * VIOLATION_TOLERANCE))
    assert on["constraints"][name]["violated"] is False and on["constraints_fulfilled"] is True


@pytest.mark.parametrize("depth_m", [0.6, 0.05])
def test_crossing_the_obstacle_is_not_fulfilling_the_constraints(balance: SimulationResult, depth_m: float) -> None:
    position = balance.series.position_m.copy()
    centre, radius = np.array(OBSTACLE["center_m"]), OBSTACLE["radius_m"]
    position[SAMPLE] = centre - np.array([radius - depth_m, 0.0, 0.0])
    m = compute_metrics(edited(balance, position_m=position))
    assert m["min_obstacle_clearance_m"] == pytest.approx(-depth_m, abs=1e-9)
    assert not any(c["violated"] for c in m["constraints"].values())
    assert m["constraints_fulfilled"] is False


def test_touching_the_obstacle_surface_is_allowed(balance: SimulationResult) -> None:
    position = balance.series.position_m.copy()
    position[SAMPLE] = np.array(OBSTACLE["center_m"]) - np.array([OBSTACLE["radius_m"], 0.0, 0.0])
    m = compute_metrics(edited(balance, position_m=position))
    assert m["min_obstacle_clearance_m"] == pytest.approx(0.0, abs=1e-12)
    assert m["constraints_fulfilled"] is True


def test_a_diverged_run_violates_everything(balance: SimulationResult) -> None:
    m = compute_metrics(dataclasses.replace(balance, diverged=True, divergence_reason="test"))
    assert all(c["violated"] for c in m["constraints"].values())
    assert m["constraints_fulfilled"] is False and m["stable"] is False and m["attitude_tracking"] is None


def test_no_obstacle_means_no_clearance(balance: SimulationResult) -> None:
    data = copy.deepcopy(HOVER_STILL)
    data["obstacles"] = []
    realised = dataclasses.replace(balance.realised, obstacle_centres_m=np.zeros((0, 3)),
                                   obstacle_radii_m=np.zeros(0), scenario=scenario_from_dict(data))
    m = compute_metrics(dataclasses.replace(balance, realised=realised))
    assert m["min_obstacle_clearance_m"] is None and m["constraints_fulfilled"] is True and m["obstacles"] == []


def tilted_vehicle(result: SimulationResult, samples: slice, angle_rad: float) -> SimulationResult:
    """Vehicle 0 off its commanded attitude by ``angle_rad`` about its x axis over ``samples``."""
    actual = result.series.vehicle_rotation.copy()
    actual[samples, 0] = result.series.vehicle_rotation_cmd[samples, 0] @ exp_so3([angle_rad, 0.0, 0.0])
    return edited(result, vehicle_rotation=actual)


def tracking_error_at(result: SimulationResult, k: int, angle_rad: float) -> tuple[float, float]:
    """(|force error|, |torque error|) of Lemma 3 with vehicle 0 tilted by ``angle_rad`` at sample ``k``."""
    s = result.series
    dz = s.vehicle_rotation_cmd[k, 0] @ (exp_so3([angle_rad, 0.0, 0.0])[:, 2] - np.array([0.0, 0.0, 1.0]))
    dY = -s.thrust_cmd_N[k, 0] * s.rotation[k].T @ dz
    return float(np.linalg.norm(dY)), float(np.linalg.norm(np.cross(result.joint_offsets_m[0], dY)))


def test_attitude_tracking_measures_a_known_tilt(balance: SimulationResult) -> None:
    angle = 0.05
    long_tilt = compute_metrics(tilted_vehicle(balance, slice(100, 200), angle))["attitude_tracking"]
    force, torque = tracking_error_at(balance, 150, angle)
    assert long_tilt["delta_R_max"] == pytest.approx(2.0 * math.sin(angle / 2.0), rel=1e-9)
    whole = compute_metrics(tilted_vehicle(balance, slice(100, 200), angle))
    assert whole["max_vehicle1_attitude_error_rad"] == pytest.approx(angle, rel=1e-6)
    assert long_tilt["delta_R_median"] == pytest.approx(0.0, abs=1e-12)  # one vehicle of six, a third of the time
    per_vehicle = np.zeros((balance.series.t_s.size, balance.joint_offsets_m.shape[0]))
    per_vehicle[100:200, 0] = 2.0 * math.sin(angle / 2.0)
    assert long_tilt["delta_R_p99"] == pytest.approx(float(np.percentile(per_vehicle, 99)), rel=1e-9, abs=1e-12)
    assert long_tilt["force_error_max_N"] == pytest.approx(force, rel=1e-9)
    assert long_tilt["torque_error_max_Nm"] == pytest.approx(torque, rel=1e-9)
    # a tilt held longer than both windows: the window means reach the instantaneous values
    assert long_tilt["force_error_window_max_N"] == pytest.approx(force, rel=1e-9)
    assert long_tilt["torque_error_window_max_Nm"] == pytest.approx(torque, rel=1e-9)
    n, T_m = balance.joint_offsets_m.shape[0], balance.max_thrust_N
    arms = float(np.sum(np.linalg.norm(balance.joint_offsets_m, axis=1)))
    assert long_tilt["delta_R_equivalent_force"] == pytest.approx(force / (n * T_m), rel=1e-9)
    assert long_tilt["delta_R_equivalent_torque"] == pytest.approx(torque / (arms * T_m), rel=1e-9)


def test_a_one_sample_tilt_is_averaged_over_each_window(balance: SimulationResult) -> None:
    from mavts_plant.study.metrics import TRACKING_FORCE_WINDOW_S, TRACKING_TORQUE_WINDOW_S

    angle = 0.05
    m = compute_metrics(tilted_vehicle(balance, slice(150, 151), angle))["attitude_tracking"]
    force, torque = tracking_error_at(balance, 150, angle)
    dt = float(balance.series.t_s[1] - balance.series.t_s[0])
    assert m["force_error_max_N"] == pytest.approx(force, rel=1e-9)
    assert m["force_error_window_max_N"] == pytest.approx(force / round(TRACKING_FORCE_WINDOW_S / dt), rel=1e-9)
    assert m["torque_error_window_max_Nm"] == pytest.approx(torque / round(TRACKING_TORQUE_WINDOW_S / dt),
                                                             rel=1e-9)


def test_a_run_shorter_than_the_window_is_averaged_over_the_run(balance: SimulationResult) -> None:
    short = dataclasses.replace(balance, series=balance.series.truncate(10))
    m = compute_metrics(tilted_vehicle(short, slice(4, 5), 0.05))["attitude_tracking"]
    force, _ = tracking_error_at(short, 4, 0.05)
    assert m["force_error_window_max_N"] == pytest.approx(force / 10.0, rel=1e-9)


def test_no_tracking_figures_without_joint_offsets_or_with_one_sample(balance: SimulationResult) -> None:
    assert compute_metrics(dataclasses.replace(balance, joint_offsets_m=None))["attitude_tracking"] is None
    one = dataclasses.replace(balance, series=balance.series.truncate(1))
    assert compute_metrics(one)["attitude_tracking"] is None
    two = dataclasses.replace(balance, series=balance.series.truncate(2))
    assert compute_metrics(two)["attitude_tracking"] is not None


def test_the_run_description_is_written_under_its_keys(balance: SimulationResult) -> None:
    """metrics.json names what the run used; a key spelt otherwise is a different format."""
    from mavts_plant.study.metrics import METRICS_VERSION

    m = compute_metrics(balance)
    sc, rs = balance.realised.scenario, balance.realised
    assert m["metrics_version"] == METRICS_VERSION
    assert m["actuator_delay_s"] == balance.actuator.delay_s
    assert m["divergence_reason"] == balance.divergence_reason
    assert m["goal_tolerances"] == {"position_m": sc.position_tolerance_m, "attitude_rad": sc.attitude_tolerance_rad,
                                    "settle_window_s": sc.settle_window_s}
    assert m["initial_position_m"] == rs.initial_position_m.tolist()
    assert m["initial_yaw_rad"] == rs.initial_yaw_rad
    assert m["obstacles"] == [{"center_m": OBSTACLE["center_m"], "radius_m": OBSTACLE["radius_m"]}]
    assert m["disturbance"] == dict(sc.disturbance.__dict__) and m["plant"] == dict(balance.extra)
    assert m["max_vehicle1_attitude_error_rad"] == pytest.approx(0.0, abs=1e-6)
    assert m["real_time_factor"] == pytest.approx(balance.simulated_s / balance.wall_time_s)
    assert compute_metrics(dataclasses.replace(balance, wall_time_s=0.0))["real_time_factor"] is None
    with pytest.raises(ValueError, match="the run recorded no samples"):
        compute_metrics(dataclasses.replace(balance, series=balance.series.truncate(0)))


def test_solver_statistics_count_failures_and_fallbacks(balance: SimulationResult) -> None:
    from mavts_plant.study.simulator import MpcRecord

    records = [MpcRecord(0.1 * k, 0.001 * (k + 1), k % 4 != 3, "none" if k % 4 != 3 else "shifted_previous")
               for k in range(100)] + [MpcRecord(10.0, math.nan, True, "")]
    m = compute_metrics(dataclasses.replace(balance, mpc=records))["mpc"]
    times_ms = np.arange(1, 101, dtype=float)
    assert m["solves"] == 101 and m["failures"] == 25 and m["fallbacks"] == 25
    assert m["median_solve_ms"] == pytest.approx(float(np.percentile(times_ms, 50)))
    assert m["p99_solve_ms"] == pytest.approx(float(np.percentile(times_ms, 99)))
    assert m["max_solve_ms"] == pytest.approx(100.0)
    none = compute_metrics(balance)["mpc"]
    assert none == {"solves": 0, "failures": 0, "fallbacks": 0, "median_solve_ms": None, "p99_solve_ms": None,
                    "max_solve_ms": None}


def test_the_tube_radii_and_the_excursion_ratio(balance: SimulationResult) -> None:
    radii = TubeRadii(0.1, 0.11, 0.2, 0.3, 0.4, 5.0, math.inf)
    nominal = balance.series.position_m.copy()
    nominal[SAMPLE] += np.array([0.0, 0.12, 0.0])
    tube = np.full(balance.series.t_s.size, 0.3)
    run = dataclasses.replace(edited(balance, nominal_position_m=nominal, tube_position_m=tube), tube=radii)
    m = compute_metrics(run)
    assert m["tube"] == {"attitude_error": 0.1, "angular_velocity_rad_s": 0.2, "position_m": 0.3,
                         "velocity_m_s": 0.4, "force_N": 5.0, "torque_Nm": None}
    assert m["max_tube_excursion_ratio"] == pytest.approx(0.12 / 0.3, rel=1e-9)


def test_the_final_errors_are_read_over_the_settle_window(balance: SimulationResult) -> None:
    """An offset just inside the window counts, one sample before it does not."""
    sc = balance.realised.scenario
    t = balance.series.t_s
    first = int(np.argmax(t >= t[-1] - sc.settle_window_s - 1e-9))
    for k, counted in ((first, True), (first - 1, False)):
        position = balance.series.position_m.copy()
        position[k] += np.array([0.0, 0.0, 0.5])
        m = compute_metrics(edited(balance, position_m=position))
        assert (m["final_position_error_m"] == pytest.approx(0.5, abs=1e-9)) is counted
        assert m["stable"] is (not counted)
    ended_early = dataclasses.replace(balance, series=balance.series.truncate(t.size - 1))
    assert compute_metrics(ended_early)["stable"] is False, "a run that stops before duration_s is not stable"


def test_opposite_tilts_cancel_inside_one_window(balance: SimulationResult) -> None:
    """The window mean is of the error vectors: a tilt and its opposite within one window leave only their sum."""
    short = dataclasses.replace(balance, series=balance.series.truncate(10))
    actual = short.series.vehicle_rotation.copy()
    errors = []
    for k, angle in ((2, 0.05), (9, -0.05)):
        actual[k, 0] = short.series.vehicle_rotation_cmd[k, 0] @ exp_so3([angle, 0.0, 0.0])
        dz = actual[k, 0][:, 2] - short.series.vehicle_rotation_cmd[k, 0][:, 2]
        errors.append(-short.series.thrust_cmd_N[k, 0] * short.series.rotation[k].T @ dz)
    m = compute_metrics(edited(short, vehicle_rotation=actual))["attitude_tracking"]
    assert m["force_error_window_max_N"] == pytest.approx(float(np.linalg.norm(sum(errors))) / 10.0, rel=1e-9)
    assert m["force_error_window_max_N"] < m["force_error_max_N"] / 10.0


# ---------------------------------------------------------------- a run away from the origin: goal, overshoot, tube

GOAL_M = np.array([1.0, -2.0, 0.5])  # [m; {E}], every component nonzero
APPROACH = np.array([0.6, 0.0, 0.8])  # unit direction from the goal to the start
LATERAL = np.array([0.0, 1.0, 0.0])  # orthogonal to APPROACH


def approach_run(result: SimulationResult, along_m: np.ndarray, lateral_m: np.ndarray) -> SimulationResult:
    """The COM at p(t) = GOAL_M + along(t) APPROACH + lateral(t) LATERAL, the realised goal at GOAL_M."""
    position = GOAL_M + along_m[:, None] * APPROACH + lateral_m[:, None] * LATERAL
    realised = dataclasses.replace(result.realised, goal_position_m=GOAL_M.copy())
    return dataclasses.replace(edited(result, position_m=position), realised=realised)


def test_the_overshoot_is_how_far_the_com_went_past_the_goal_along_the_approach(balance: SimulationResult) -> None:
    """Start 0.5 m from the goal, dip 0.04 m past it with a 0.2 m sideways swing, end on the goal.

    The overshoot is 0.04 m (the sideways swing does not count); the final error is that of the last
    2 s, where the COM sits on the goal: 0.
    """
    T = balance.series.t_s.size
    along = np.concatenate([np.linspace(0.5, -0.04, 60), np.linspace(-0.04, 0.0, 40), np.zeros(T - 100)])
    lateral = np.zeros(T)
    lateral[20:80] = 0.2 * np.sin(np.linspace(0.0, math.pi, 60))
    m = compute_metrics(approach_run(balance, along, lateral))
    assert m["position_overshoot_m"] == pytest.approx(0.04, abs=1e-12)
    assert m["final_position_error_m"] == pytest.approx(0.0, abs=1e-12)
    assert m["stable"] is True


def test_a_run_that_never_passes_the_goal_has_no_overshoot(balance: SimulationResult) -> None:
    """Approaching from 3 m without crossing the goal plane: overshoot 0 (not the distance, not a floor)."""
    T = balance.series.t_s.size
    along = np.concatenate([np.linspace(3.0, 0.0, 100), np.zeros(T - 100)])
    m = compute_metrics(approach_run(balance, along, np.zeros(T)))
    assert m["position_overshoot_m"] == 0.0


def test_a_start_at_the_goal_measures_the_largest_distance_from_it(balance: SimulationResult) -> None:
    """Start on the goal (span 0, no approach direction): the overshoot is max_t ||p0 - p_d|| = 0.3 m."""
    T = balance.series.t_s.size
    lateral = np.zeros(T)
    lateral[40] = 0.3
    m = compute_metrics(approach_run(balance, np.zeros(T), lateral))
    assert m["position_overshoot_m"] == pytest.approx(0.3, abs=1e-12)


def test_a_start_within_a_micrometre_of_the_goal_counts_as_at_the_goal(balance: SimulationResult) -> None:
    """||p0(0) - p_d|| = 1e-6 m exactly is not a direction to measure along: max distance it is (0.3 m)."""
    position = balance.series.position_m.copy()  # the goal is the origin
    position[0] = [1e-6, 0.0, 0.0]
    position[40] = [0.0, 0.3, 0.0]
    assert np.linalg.norm(position[0] - balance.realised.goal_position_m) == 1e-6  # exactly the threshold
    assert compute_metrics(edited(balance, position_m=position))["position_overshoot_m"] == pytest.approx(0.3,
                                                                                                          abs=1e-12)


def test_the_final_error_is_measured_from_the_goal_away_from_the_origin(balance: SimulationResult) -> None:
    """A COM held 0.1 m beside a goal at (1, -2, 0.5) m: final error 0.1 m, stable (c1 = 0.15 m)."""
    T = balance.series.t_s.size
    m = compute_metrics(approach_run(balance, np.zeros(T), np.full(T, 0.1)))
    assert m["final_position_error_m"] == pytest.approx(0.1, abs=1e-12)
    assert m["stable"] is True


def test_the_tube_excursion_is_the_largest_per_sample_ratio_away_from_the_origin(balance: SimulationResult) -> None:
    """Nominal 0.12 m off at one sample (tube 0.3 m) and 0.09 m off at another (tube 0.1 m): max ratio 0.9.

    The ratio is per sample ||p0 - p_bar|| / r_p, with the run 3.7 m from the origin.
    """
    T = balance.series.t_s.size
    run = approach_run(balance, np.zeros(T), np.zeros(T))
    nominal = run.series.position_m.copy()
    nominal[30] += np.array([0.0, 0.12, 0.0])
    nominal[60] += np.array([0.09, 0.0, 0.0])
    tube = np.full(T, 0.3)
    tube[60] = 0.1
    m = compute_metrics(edited(run, nominal_position_m=nominal, tube_position_m=tube))
    assert m["max_tube_excursion_ratio"] == pytest.approx(0.9, rel=1e-9)
    tube[60] = 0.3  # now 0.12 / 0.3 at sample 30 is the largest
    m = compute_metrics(edited(run, nominal_position_m=nominal, tube_position_m=tube))
    assert m["max_tube_excursion_ratio"] == pytest.approx(0.4, rel=1e-9)


def test_no_tube_means_a_null_tube_entry(balance: SimulationResult) -> None:
    assert balance.tube is None
    assert compute_metrics(balance)["tube"] is None


# ---------------------------------------------------------------- bounds that are met exactly

def test_a_margin_of_exactly_minus_the_tolerance_is_not_a_violation(balance: SimulationResult) -> None:
    """Rate limit 1e-9 rad/s and ||omega0|| = 2e-9 rad/s: margin exactly -VIOLATION_TOLERANCE, on the set.

    (Binary-exact: 1e-9 - 2e-9 is -1e-9 to the bit.) 3e-9 rad/s gives -2e-9, a violation.
    """
    data = copy.deepcopy(HOVER_STILL)
    data["constraints"]["angular_rate_max_rad_s"] = VIOLATION_TOLERANCE
    realised = dataclasses.replace(balance.realised, scenario=scenario_from_dict(data))
    for rate, violated in ((2.0 * VIOLATION_TOLERANCE, False), (3.0 * VIOLATION_TOLERANCE, True)):
        omega = np.zeros_like(balance.series.angular_velocity_rad_s)
        omega[SAMPLE] = [rate, 0.0, 0.0]
        m = compute_metrics(dataclasses.replace(edited(balance, angular_velocity_rad_s=omega), realised=realised))
        assert m["constraints"]["angular_rate"]["min_margin"] == VIOLATION_TOLERANCE - rate
        assert m["constraints"]["angular_rate"]["violated"] is violated
        assert m["constraints_fulfilled"] is (not violated)


def with_tolerances(result: SimulationResult, position_m: float, attitude_rad: float) -> SimulationResult:
    sc = dataclasses.replace(result.realised.scenario, position_tolerance_m=position_m,
                             attitude_tolerance_rad=attitude_rad)
    return dataclasses.replace(result, realised=dataclasses.replace(result.realised, scenario=sc))


def test_final_errors_equal_to_their_tolerances_are_stable(balance: SimulationResult) -> None:
    """Problem 1's goal set is closed: ||p0 - p_d|| <= c1 and ||log(R_d^T R0)|| <= c2 at equality."""
    k = balance.series.t_s.size - 50  # inside the settle window
    position = balance.series.position_m.copy()
    position[k] = [0.0, 0.0, 0.125]
    rotation = balance.series.rotation.copy()
    rotation[k] = balance.realised.goal_rotation @ exp_so3([0.0, 0.0, 0.0625])
    run = edited(balance, position_m=position, rotation=rotation)
    m = compute_metrics(run)
    final_pos, final_att = m["final_position_error_m"], m["final_attitude_error_rad"]
    assert final_pos == 0.125 and final_att == pytest.approx(0.0625, rel=1e-6)
    assert compute_metrics(with_tolerances(run, final_pos, final_att))["stable"] is True
    assert compute_metrics(with_tolerances(run, math.nextafter(final_pos, 0.0), final_att))["stable"] is False
    assert compute_metrics(with_tolerances(run, final_pos, math.nextafter(final_att, 0.0)))["stable"] is False


def test_the_settle_window_starts_1e_9_s_early_inclusive(balance: SimulationResult) -> None:
    """A sample stamped exactly t_end - settle_window_s - 1e-9 (the round-off slack) is inside the window."""
    sc = balance.realised.scenario
    t = balance.series.t_s.copy()
    k = int(np.argmax(t >= t[-1] - sc.settle_window_s - 1e-9))
    t[k] = t[-1] - sc.settle_window_s - 1e-9
    assert t[k - 1] < t[k] < t[k + 1]
    position = balance.series.position_m.copy()
    position[k] += np.array([0.0, 0.0, 0.5])
    m = compute_metrics(edited(balance, t_s=t, position_m=position))
    assert m["final_position_error_m"] == pytest.approx(0.5, abs=1e-9) and m["stable"] is False


def test_a_run_ending_1e_6_s_short_of_its_duration_has_finished(balance: SimulationResult) -> None:
    """The last sample at exactly duration_s - 1e-6 (the slack for the time stamps' round-off) counts as finished."""
    t = balance.series.t_s.copy()
    t[-1] = balance.realised.scenario.duration_s - 1e-6
    assert compute_metrics(edited(balance, t_s=t))["stable"] is True
    t[-1] = math.nextafter(balance.realised.scenario.duration_s - 1e-6, 0.0)
    assert compute_metrics(edited(balance, t_s=t))["stable"] is False


def test_an_empty_run_is_refused_with_exactly_its_message(balance: SimulationResult) -> None:
    with pytest.raises(ValueError, match=r"^the run recorded no samples$"):
        compute_metrics(dataclasses.replace(balance, series=balance.series.truncate(0)))

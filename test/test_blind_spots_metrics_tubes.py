"""The offline judge of a run, continued: the first vehicle's attitude error, Lemma 3's window figures, every
tube of (41) and Remark 2's U_w count, on the static balance of ``test_blind_spots_metrics`` edited sample by
sample to known values."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from mavts_controller.so3 import exp_so3
from mavts_plant.study.metrics import VIOLATION_TOLERANCE, compute_metrics, tube_excursions
from mavts_plant.study.simulator import SimulationResult
from test_blind_spots_metrics import SAMPLE, balance, edited, tilted_vehicle, tracking_error_at


# ---------------------------------------------------------------- vehicle attitude and Lemma 3 figures

def test_the_vehicle1_attitude_error_is_of_the_first_vehicle_against_its_own_command(
        balance: SimulationResult) -> None:
    """Vehicle 2 commanded elsewhere (and following) leaves vehicle 1's error at 0; vehicle 1 off by 0.07 rad shows."""
    cmd = balance.series.vehicle_rotation_cmd.copy()
    actual = balance.series.vehicle_rotation.copy()
    cmd[:, 1] = cmd[:, 1] @ exp_so3([0.3, 0.0, 0.0])
    actual[:, 1] = cmd[:, 1]
    run = edited(balance, vehicle_rotation_cmd=cmd, vehicle_rotation=actual)
    assert compute_metrics(run)["max_vehicle1_attitude_error_rad"] == pytest.approx(0.0, abs=1e-6)
    actual[SAMPLE, 0] = cmd[SAMPLE, 0] @ exp_so3([0.0, 0.07, 0.0])
    run = edited(balance, vehicle_rotation_cmd=cmd, vehicle_rotation=actual)
    assert compute_metrics(run)["max_vehicle1_attitude_error_rad"] == pytest.approx(0.07, rel=1e-6)


def test_half_turns_with_round_off_measure_pi(balance: SimulationResult) -> None:
    """Half-turns about seeded random axes: traces a few ulp below -1 still give an angle of pi, never NaN."""
    from mavts_plant.study.metrics import rotation_angle_rad

    rng = np.random.default_rng(7)
    axes = rng.normal(size=(64, 3))
    R = np.array([exp_so3(math.pi * a / np.linalg.norm(a)) for a in axes])
    assert np.any(np.trace(R, axis1=1, axis2=2) < -1.0), "the sample must hold traces below -1"
    angles = rotation_angle_rad(R)
    np.testing.assert_allclose(angles, math.pi, atol=1e-7)


def test_one_tilted_value_in_1806_leaves_the_p99_at_zero(balance: SimulationResult) -> None:
    """One vehicle off for one sample of 301 (1 of 1806 values): p99 is 0, the max is the chord 2 sin(a/2)."""
    angle = 0.05
    m = compute_metrics(tilted_vehicle(balance, slice(150, 151), angle))["attitude_tracking"]
    assert m["delta_R_p99"] == pytest.approx(0.0, abs=1e-12)
    assert m["delta_R_max"] == pytest.approx(2.0 * math.sin(angle / 2.0), rel=1e-9)


def test_the_window_length_is_independent_of_the_time_origin(balance: SimulationResult) -> None:
    """The same run stamped from t = 10 s: the windows still span 28 and 67 samples of 0.01 s."""
    angle = 0.05
    late = edited(balance, t_s=balance.series.t_s + 10.0)
    m = compute_metrics(tilted_vehicle(late, slice(150, 151), angle))["attitude_tracking"]
    force, torque = tracking_error_at(balance, 150, angle)
    assert m["force_error_window_max_N"] == pytest.approx(force / 28.0, rel=1e-9)
    assert m["torque_error_window_max_Nm"] == pytest.approx(torque / 67.0, rel=1e-9)


def test_a_run_sampled_coarser_than_the_windows_uses_one_sample_windows(balance: SimulationResult) -> None:
    """Samples 1 s apart (longer than 0.28 s and 0.67 s): each window is one sample, the means are the values."""
    angle = 0.05
    coarse = edited(balance, t_s=np.arange(balance.series.t_s.size, dtype=float))
    m = compute_metrics(tilted_vehicle(coarse, slice(150, 151), angle))["attitude_tracking"]
    force, torque = tracking_error_at(balance, 150, angle)
    assert m["force_error_window_max_N"] == pytest.approx(force, rel=1e-9)
    assert m["torque_error_window_max_Nm"] == pytest.approx(torque, rel=1e-9)


def test_the_torque_equivalent_delta_R_for_short_arms_and_for_none(balance: SimulationResult) -> None:
    """Arms scaled to 0.2 of the paper's (sum 0.596 m < 1 m): L_tau / (sum |l_i| T_m); all joints at the COM: null."""
    angle = 0.05
    short_arms = dataclasses.replace(balance, joint_offsets_m=0.2 * balance.joint_offsets_m)
    m = compute_metrics(tilted_vehicle(short_arms, slice(100, 200), angle))["attitude_tracking"]
    arms = float(np.sum(np.linalg.norm(short_arms.joint_offsets_m, axis=1)))
    assert arms == pytest.approx(0.2 * (0.35 * 2 + 4 * math.hypot(0.35, 0.45)), rel=1e-6) and arms < 1.0
    _, torque = tracking_error_at(short_arms, 150, angle)
    assert m["torque_error_window_max_Nm"] == pytest.approx(torque, rel=1e-9)
    assert m["delta_R_equivalent_torque"] == pytest.approx(torque / (arms * balance.max_thrust_N), rel=1e-9)
    at_com = dataclasses.replace(balance, joint_offsets_m=np.zeros_like(balance.joint_offsets_m))
    m = compute_metrics(tilted_vehicle(at_com, slice(100, 200), angle))["attitude_tracking"]
    assert m["torque_error_max_Nm"] == 0.0 and m["delta_R_equivalent_torque"] is None
    assert m["delta_R_equivalent_force"] > 0.0


# --------------------------------------------------------------------------- every tube of (41), Remark 2's U_w
def with_tubes(result: SimulationResult, attitude: dict[int, tuple[float, float]] | None = None,
               velocity: dict[int, float] | None = None, margins: dict[int, tuple[float, float, float]] | None = None
               ) -> SimulationResult:
    """``result`` with the tube series set sample by sample, NaN (no tube-MPC diagnostics) elsewhere.

    ``attitude``: sample -> (angle of R_bar0^T R0 [rad] about e1, attitude tube L_R); ``velocity``: sample ->
    velocity and rate tube ratio; ``margins``: sample -> margins of u_0,d in U_w (horizontal, vertical [N],
    torque [N m])."""
    n = len(result.series.rotation)
    nominal = np.full((n, 3, 3), np.nan)
    tube_attitude, ratio, margin = np.full(n, np.nan), np.full(n, np.nan), np.full((n, 3), np.nan)
    for k, (angle, radius) in (attitude or {}).items():
        nominal[k] = result.series.rotation[k] @ exp_so3(np.array([angle, 0.0, 0.0])).T
        tube_attitude[k] = radius
    for k, value in (velocity or {}).items():
        ratio[k] = value
    for k, value in (margins or {}).items():
        margin[k] = value
    return edited(result, nominal_rotation=nominal, tube_attitude=tube_attitude, velocity_tube_ratio=ratio,
                  rate_tube_ratio=2.0 * ratio, wrench_margin=margin)


def test_the_attitude_tube_ratio_is_the_angle_over_asin_of_the_radius(balance: SimulationResult) -> None:
    """||log(R_bar^T R)|| / asin(L_R): 0.06 rad in a tube of 0.2 is 0.06 / asin(0.2); a radius above 1 is read
    as 1 (asin 1 = pi/2); a radius at or below 0 is no tube, skipped like a sample without one (no warning)."""
    inside = tube_excursions(with_tubes(balance, attitude={10: (0.06, 0.2), 11: (0.0, 0.0), 12: (0.01, 0.3)}))
    assert inside["max_attitude_tube_excursion_ratio"] == pytest.approx(0.06 / math.asin(0.2), rel=1e-9)
    wide = tube_excursions(with_tubes(balance, attitude={10: (1.0, 1.5), 11: (0.06, 0.2)}))
    assert wide["max_attitude_tube_excursion_ratio"] == pytest.approx(1.0 / (0.5 * math.pi), rel=1e-9)
    for radius in (0.0, -0.1):
        no_tube = tube_excursions(with_tubes(balance, attitude={10: (0.06, radius)}))
        assert no_tube["max_attitude_tube_excursion_ratio"] is None, radius


def test_the_velocity_and_rate_tube_ratios_are_their_largest_finite_values(balance: SimulationResult) -> None:
    m = tube_excursions(with_tubes(balance, velocity={10: 0.3, 11: 1.7, 12: 0.9}))
    assert m["max_velocity_tube_excursion_ratio"] == 1.7
    assert m["max_angular_velocity_tube_excursion_ratio"] == 3.4
    none = tube_excursions(with_tubes(balance))
    assert none["max_velocity_tube_excursion_ratio"] is None and none["max_attitude_tube_excursion_ratio"] is None


def test_a_wrench_outside_U_w_is_counted_per_tick_beyond_the_tolerance(balance: SimulationResult) -> None:
    """Five ticks with margins: 3 N and 4 N outside the cylinder (5 N away), 2e-9 N m outside the ball, exactly
    the 1e-9 tolerance outside the ball, exactly 1e-9 N outside the cylinder, and inside: 2 of 5 are outside,
    at worst 5 N and 2e-9 N m. Without diagnostics there is nothing to count."""
    margins = {10: (-3.0, -4.0, 0.5), 11: (1.0, 1.0, -2e-9), 12: (1.0, 1.0, -VIOLATION_TOLERANCE),
               13: (-VIOLATION_TOLERANCE, 1.0, 1.0), 14: (2.0, 2.0, 2.0)}
    m = tube_excursions(with_tubes(balance, margins=margins))
    assert m["wrench_outside_admissible_fraction"] == 0.4
    assert m["max_wrench_outside_admissible"] == {"force_N": 5.0, "torque_Nm": 2e-9}
    none = tube_excursions(with_tubes(balance))
    assert none["wrench_outside_admissible_fraction"] is None and none["max_wrench_outside_admissible"] is None

"""Every tube in every run: each new metric on runs built to violate it, and on runs that keep it.

The violating runs are the tube-MPC on the full plant, hovering, with a gust added to the
scenario's seeded disturbance: a load rotational gust pushes the load out of its attitude
(and rate) tube; a translational gust makes the ancillary law ask for a force outside U_w.
"""
from __future__ import annotations

import numpy as np
import pytest
from mavts_plant.disturbance import DisturbanceGenerator, DisturbanceSample
from mavts_plant.monitors import wrench_outside
from mavts_plant.scenario import load_scenario, scenario_from_dict
from mavts_plant.study.metrics import compute_metrics
from mavts_plant.study.simulator import SimulationSettings, simulate

NEW_KEYS = ("max_attitude_tube_excursion_ratio", "max_velocity_tube_excursion_ratio",
            "max_angular_velocity_tube_excursion_ratio", "wrench_outside_admissible_fraction",
            "max_wrench_outside_admissible")
_PLANTS: dict = {}


class Gust:
    """The run's seeded draws plus a constant acceleration in [start, end) [s] (load channels only)."""

    def __init__(self, inner: DisturbanceGenerator, start_s: float, end_s: float,
                 linear_m_s2=(0.0, 0.0, 0.0), angular_rad_s2=(0.0, 0.0, 0.0)) -> None:
        self.inner, self.start_s, self.end_s = inner, start_s, end_s
        self.linear, self.angular = np.asarray(linear_m_s2, float), np.asarray(angular_rad_s2, float)

    def at(self, t_s: float) -> DisturbanceSample:
        d = self.inner.at(t_s)
        on = float(self.start_s <= t_s < self.end_s)
        return DisturbanceSample(load_accel_m_s2=d.load_accel_m_s2 + on * self.linear,
                                 load_ang_accel_rad_s2=d.load_ang_accel_rad_s2 + on * self.angular,
                                 vehicle_ang_accel_rad_s2=d.vehicle_ang_accel_rad_s2,
                                 vehicle_accel_m_s2=d.vehicle_accel_m_s2)


def _hover_dict(duration_s: float = 3.0) -> dict:
    """The packaged ``hover`` (start = goal) without obstacles, as a scenario mapping."""
    sc = load_scenario("hover")
    return {"name": "hover_gust", "duration_s": duration_s,
            "initial": {"position_m": sc.initial_position_m.tolist(),
                        "rotation_vector_rad": sc.initial_rotation_vector_rad.tolist()},
            "goal": {"position_m": sc.goal_position_m.tolist(),
                     "rotation_vector_rad": sc.goal_rotation_vector_rad.tolist()},
            "obstacles": [], "constraints": {"load_tilt_cos": [0.8, 0.85], "joint_cos_min": 0.7,
                                             "angular_rate_max_rad_s": 1.0},
            "disturbance": {"vehicle_rad_s2": 1.0, "load_m_s2": 1.0, "load_rad_s2": 1.0},
            "randomize": {"position_m": [0.0, 0.0, 0.0], "yaw_rad": 0.0}, "tolerances": {"settle_window_s": 1.0}}


def _hover(duration_s: float = 3.0):
    return scenario_from_dict(_hover_dict(duration_s))


def _run(paper_airframe, **gust):
    wrap = (lambda g: Gust(g, 1.0, 1.4, **gust)) if gust else None
    result = simulate(paper_airframe, _hover(), SimulationSettings(controller="tube_mpc", seed=3),
                      plant_cache=_PLANTS, wrap_disturbance=wrap)
    return compute_metrics(result)


@pytest.fixture(scope="module")
def calm(paper_airframe):
    return _run(paper_airframe)


@pytest.mark.slow  # closed-loop tube-MPC runs of the hover scenario
def test_a_calm_hover_stays_in_every_tube_and_in_U_w(calm):
    for key in NEW_KEYS:
        assert calm[key] is not None, key
    assert 0.0 < calm["max_attitude_tube_excursion_ratio"] < 1.0
    assert 0.0 < calm["max_velocity_tube_excursion_ratio"] < 1.0
    assert 0.0 < calm["max_angular_velocity_tube_excursion_ratio"] < 1.0
    assert calm["wrench_outside_admissible_fraction"] == 0.0
    assert calm["max_wrench_outside_admissible"] == {"force_N": 0.0, "torque_Nm": 0.0}


@pytest.mark.slow  # closed-loop tube-MPC runs of the hover scenario
def test_a_rotational_gust_pushes_the_load_out_of_its_attitude_tube(paper_airframe, calm):
    """10 rad/s² about the load's x axis for 0.4 s: more than the tube's b_r, beyond what τ_m can hold."""
    m = _run(paper_airframe, angular_rad_s2=(10.0, 0.0, 0.0))
    assert m["max_attitude_tube_excursion_ratio"] > 1.0 > calm["max_attitude_tube_excursion_ratio"]
    assert m["max_angular_velocity_tube_excursion_ratio"] > 1.0


@pytest.mark.slow  # closed-loop tube-MPC runs of the hover scenario
def test_a_translational_gust_asks_for_a_wrench_outside_U_w(paper_airframe, calm):
    """12 m/s² sideways for 0.4 s: the position/velocity feedback asks more force than S5 has."""
    m = _run(paper_airframe, linear_m_s2=(12.0, 0.0, 0.0))
    assert m["max_velocity_tube_excursion_ratio"] > 1.0 > calm["max_velocity_tube_excursion_ratio"]
    assert 0.0 < m["wrench_outside_admissible_fraction"] < 1.0
    assert m["max_wrench_outside_admissible"]["force_N"] > 1.0


def test_wrench_distance_to_the_cylinder_and_the_ball():
    margins = np.array([[1.0, 2.0, 0.5],      # inside
                        [-3.0, -4.0, 0.0],    # off the rim: 5 N from S5, on S7's surface
                        [-3.0, 1.0, -0.25],   # radially out, torque out
                        [np.nan, 1.0, 1.0]])  # no diagnostics
    force, torque = wrench_outside(margins)
    assert force[:3] == pytest.approx([0.0, 5.0, 3.0]) and torque[:3] == pytest.approx([0.0, 0.0, 0.25])
    assert np.isnan(force[3]) and np.isnan(torque[3])


def test_the_baseline_has_no_tube_and_says_so(paper_airframe):
    sc = _hover(1.0)
    m = compute_metrics(simulate(paper_airframe, sc, SimulationSettings(controller="baseline", seed=3),
                                 plant_cache=_PLANTS))
    for key in NEW_KEYS:
        assert m[key] is None, key


def test_the_vehicles_translational_disturbance_changes_only_runs_it_is_on_in(paper_airframe):
    """d_i,t draws come from the same call as the other channels: turning it on leaves their draws alone."""
    data = _hover_dict(1.5)
    off = scenario_from_dict(data)
    on = scenario_from_dict({**data, "disturbance": {**data["disturbance"], "vehicle_m_s2": 1.0}})
    g_off, g_on = DisturbanceGenerator(off.disturbance, 6, 11), DisturbanceGenerator(on.disturbance, 6, 11)
    for t in np.arange(0.0, 0.5, 0.01):
        a, b = g_off.at(t), g_on.at(t)
        assert np.array_equal(a.load_accel_m_s2, b.load_accel_m_s2)
        assert np.array_equal(a.vehicle_ang_accel_rad_s2, b.vehicle_ang_accel_rad_s2)
        assert not a.vehicle_accel_m_s2.any() and np.all(np.abs(b.vehicle_accel_m_s2) <= 1.0)
        assert np.abs(b.vehicle_accel_m_s2).max() > 0.0
    settings = SimulationSettings(controller="tube_mpc", seed=2)
    m_off = compute_metrics(simulate(paper_airframe, off, settings, plant_cache=_PLANTS))
    m_on = compute_metrics(simulate(paper_airframe, on, settings, plant_cache=_PLANTS))
    m_off2 = compute_metrics(simulate(paper_airframe, off, settings, plant_cache=_PLANTS))
    assert m_off["final_position_error_m"] == m_off2["final_position_error_m"]  # bit-identical when off
    assert m_on["final_position_error_m"] != m_off["final_position_error_m"]
    assert m_on["disturbance"]["vehicle_m_s2"] == 1.0 and m_off["disturbance"]["vehicle_m_s2"] == 0.0
    assert m_on["plant"]["disturbance_seed"] == m_off["plant"]["disturbance_seed"]


def test_the_paper_scenarios_carry_the_vehicles_translational_disturbance():
    """5.1.1: d_i ~ U(-1, 1) on the aircraft, read for d_i,r and d_i,t alike; Fig. 7's band in paper_fig7."""
    for name in ("paper", "paper_admissible", "paper_fig7"):
        sc = load_scenario(name)
        assert sc.disturbance.vehicle_m_s2 == 1.0 and sc.disturbance.vehicle_rad_s2 == 1.0, name
    fig7 = load_scenario("paper_fig7").constraints
    assert fig7.load_tilt_cos == (0.7, 0.85) and fig7.controlled_tilt_cos == (0.78, 0.85)
    assert load_scenario("paper").constraints.controlled_tilt_cos == (0.8, 0.85)


def test_fig7_controller_band_and_the_wrench_sets_it_trades(paper_airframe):
    """Fig. 7's lower edge 0.7 equals L_c: no wrench set holds the load there; 0.77 is the lowest that exists."""
    from mavts_controller.airframe import build_system_model
    from mavts_controller.controller_setup import airframe_with_state_limits
    from mavts_controller.wrench_set import admissible_wrench_set

    def tau_m(lo):
        af = airframe_with_state_limits(paper_airframe, (lo, 0.85), 1.0, 0.7)
        return admissible_wrench_set(build_system_model(af), af).tau_m_Nm

    for lo in (0.7, 0.76):
        with pytest.raises(ValueError, match="not reachable inside U_T"):
            tau_m(lo)
    paper_band, lowest, chosen = tau_m(0.8), tau_m(0.77), tau_m(0.78)
    assert 0.0 < lowest < paper_band / 3.0 and chosen > 1.8 * lowest

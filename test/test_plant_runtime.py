"""Real-time stepping of the plant: catch-up, overrun accounting, ground support."""
from __future__ import annotations

import numpy as np
import pytest
from mavts_controller.state import VehicleCommand
from mavts_plant.plant_runtime import RealTimePlant, build_plant
from mavts_plant.scenario import scenario_from_dict
from mavts_plant.study.simulator import SimulationSettings

LEVEL = np.eye(3)


def ground_scenario() -> dict:
    return {
        "name": "ground", "duration_s": 5.0,
        "initial": {"position_m": [0.0, 0.0, 0.0], "rotation_vector_rad": [0.0, 0.0, 0.0]},
        "goal": {"position_m": [0.0, 0.0, -2.0], "rotation_vector_rad": [0.0, 0.0, 0.0]},
        "obstacles": [],
        "constraints": {"load_tilt_cos": [0.9, 1.0], "joint_cos_min": 0.7, "angular_rate_max_rad_s": 1.0},
        "disturbance": {"vehicle_rad_s2": 0.0, "load_m_s2": 0.0, "load_rad_s2": 0.0},
        "randomize": {"position_m": [0.0, 0.0, 0.0], "yaw_rad": 0.0},
    }


def commands(n: int, thrust_N: float) -> list[VehicleCommand]:
    return [VehicleCommand(rotation_cmd=LEVEL, body_rate_cmd_rad_s=np.zeros(3), thrust_N=thrust_N)] * n


def test_catches_up_then_counts_overruns(prototype_airframe) -> None:
    plant, disturbance, _ = build_plant(prototype_airframe, scenario_from_dict(ground_scenario()),
                                        SimulationSettings(seed=3, compile_plant=False))
    runtime = RealTimePlant(plant, disturbance, start_time_s=100.0, max_catch_up_periods=5, ground_z_m=0.0)
    runtime.set_commands(commands(plant.n, 0.0))
    assert runtime.advance_to(100.0) == 0
    assert runtime.advance_to(100.03) == 3           # three periods due: caught up in one call
    assert runtime.advance_to(100.5) == 5            # 47 due, 5 run, the rest skipped and counted
    assert runtime.overruns == 1 and runtime.periods_skipped == 42
    assert runtime.sim_time_s == pytest.approx(0.08)
    assert runtime.advance_to(100.51) == 1           # back in step with the clock


def test_ground_holds_the_load_until_lift_exceeds_weight(prototype_airframe) -> None:
    plant, disturbance, _ = build_plant(prototype_airframe, scenario_from_dict(ground_scenario()),
                                        SimulationSettings(seed=0, compile_plant=False))
    runtime = RealTimePlant(plant, disturbance, start_time_s=0.0, ground_z_m=0.0)
    weight_N = plant.model.rigid_body.m_t_kg * plant.model.rigid_body.gravity_m_s2
    runtime.set_commands(commands(plant.n, 0.0))  # motors idle: it rests
    for k in range(1, 51):
        runtime.advance_to(k * 0.01)
    assert runtime.grounded
    np.testing.assert_allclose(plant.position_m(), [0.0, 0.0, 0.0], atol=1e-12)
    runtime.set_commands(commands(plant.n, 1.3 * weight_N / plant.n))
    for k in range(51, 151):
        runtime.advance_to(k * 0.01)
    assert not runtime.grounded
    assert plant.position_m()[2] < -0.1                # climbed (z down)
    runtime.set_commands(commands(plant.n, 0.5 * weight_N / plant.n))
    for k in range(151, 451):
        runtime.advance_to(k * 0.01)
    assert runtime.grounded                             # came down and stopped at the ground
    assert plant.position_m()[2] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(plant.velocity_m_s(), 0.0, atol=1e-12)
    assert plant.rotation()[2, 2] == pytest.approx(1.0, abs=1e-12)  # settled level on its gear


def test_same_seed_same_disturbances(prototype_airframe) -> None:
    scenario = dict(ground_scenario(), disturbance={"vehicle_rad_s2": 1.0, "load_m_s2": 1.0, "load_rad_s2": 1.0})
    draws = []
    for _ in range(2):
        _, disturbance, _ = build_plant(prototype_airframe, scenario_from_dict(scenario),
                                        SimulationSettings(seed=11, compile_plant=False))
        draws.append(np.concatenate([disturbance.at(t).as_vector() for t in (0.0, 0.01, 0.02)]))
    np.testing.assert_array_equal(draws[0], draws[1])
    assert np.all(np.abs(draws[0]) <= 1.0) and np.any(draws[0] != 0.0)


def test_wrong_number_of_commands_is_refused(prototype_airframe) -> None:
    plant, disturbance, _ = build_plant(prototype_airframe, scenario_from_dict(ground_scenario()),
                                        SimulationSettings(seed=0, compile_plant=False))
    runtime = RealTimePlant(plant, disturbance, start_time_s=0.0)
    with pytest.raises(ValueError, match="n = 3"):
        runtime.set_commands(commands(2, 1.0))

"""Vehicle health from telemetry, and the sets and allocation left after a vehicle fails."""
from __future__ import annotations

import math

import numpy as np
import pytest
from mavts_controller.airframe import build_system_model, load_airframe
from mavts_controller.allocation import Allocator
from mavts_controller.mpc import configure
from mavts_controller.vehicle_health import HealthSettings, VehicleHealthMonitor
from mavts_controller.vehicle_loss import loss_configuration, select, thrust_limits
from mavts_controller.wrench_set import admissible_wrench_set

T_A = 0.041
DT = 0.01
T_M = 33.0


def _monitor() -> VehicleHealthMonitor:
    return VehicleHealthMonitor(6, HealthSettings(time_constant_s=T_A, max_thrust_N=T_M))


def _fly(monitor: VehicleHealthMonitor, command_N: np.ndarray, produced, ticks: int, t0: float = 0.0):
    """Feed ``ticks`` ticks: each vehicle's thrust follows ``produced(k) * command`` through the lag."""
    a = math.exp(-DT / T_A)
    thrust = command_N.copy()
    found = []
    for k in range(ticks):
        thrust = a * thrust + (1.0 - a) * produced(k) * command_N
        found += monitor.update(t0 + (k + 1) * DT, thrust, command_N, np.zeros(6))
    return found


def test_a_healthy_fleet_is_never_reported_and_a_common_drop_is_not_a_failure() -> None:
    monitor = _monitor()
    command = np.array([19.0, 18.5, 20.0, 19.5, 18.0, 21.0])
    monitor.update(0.0, command, command)
    assert _fly(monitor, command, lambda k: 1.0, 200) == []
    # every vehicle 13 % short alike (the thrust-lag effect of busy attitude loops): no failure
    assert _fly(monitor, command, lambda k: 0.87, 100, t0=2.0) == []


@pytest.mark.parametrize(("fraction", "ticks", "capacity"), [(0.0, 3, (0.0, 0.3)), (0.5, 5, (0.5, 0.8))])
def test_a_failed_vehicle_is_found_within_the_stated_ticks(fraction: float, ticks: int,
                                                           capacity: tuple[float, float]) -> None:
    monitor = _monitor()
    command = np.full(6, 19.0)
    monitor.update(0.0, command, command)
    a = math.exp(-DT / T_A)
    speed = np.ones(6)  # relative rotor speed; the failed motor's command is scaled by sqrt(fraction)
    target = np.ones(6)
    target[2] = math.sqrt(fraction)
    found = []
    for k in range(10):
        speed = a * speed + (1.0 - a) * target
        found += monitor.update((k + 1) * DT, command * speed ** 2, command, np.zeros(6))
        if found:
            break
    assert [f.vehicle for f in found] == [2]
    assert k + 1 <= ticks
    assert capacity[0] <= found[0].capacity <= capacity[1]
    # one failure is watched for: nothing more is reported afterwards, whatever happens
    assert _fly(monitor, command, lambda k: 0.0, 20, t0=1.0) == []


def test_saturated_or_turning_vehicles_are_not_judged() -> None:
    monitor = _monitor()
    command = np.full(6, 19.0)
    command[0] = 0.95 * T_M  # the mixer gives up thrust for torque up there
    monitor.update(0.0, command, command)
    for k in range(10):
        reported = command.copy()
        reported[0] *= 0.6
        reported[1] *= 0.6
        error = np.zeros(6)
        error[1] = 0.3  # vehicle 1 is being turned hard
        assert monitor.update((k + 1) * DT, reported, command, error) == []


def test_bad_telemetry_and_settings_are_refused() -> None:
    monitor = _monitor()
    with pytest.raises(ValueError, match="reported_thrust_N must be 6 finite values"):
        monitor.update(0.0, [1.0, 2.0], None)
    with pytest.raises(ValueError, match="commanded_thrust_N must have 6 values"):
        monitor.update(0.1, np.ones(6), [1.0])
    with pytest.raises(ValueError, match="shortfall_fraction = 1.5 must be in"):
        HealthSettings(time_constant_s=T_A, max_thrust_N=T_M, shortfall_fraction=1.5)
    with pytest.raises(ValueError, match="persistence_ticks = 0 must be an int >= 1"):
        HealthSettings(time_constant_s=T_A, max_thrust_N=T_M, persistence_ticks=0)


@pytest.fixture(scope="module")
def paper():
    airframe = load_airframe("paper_6quad")
    model = build_system_model(airframe)
    return airframe, model, admissible_wrench_set(model, airframe)


def test_the_lost_vehicle_case_allocates_its_wrench_set_without_that_vehicle(paper) -> None:
    airframe, model, healthy = paper
    case = loss_configuration(model, airframe, configure.mpc_weights(airframe), (), 1, 0.0, healthy)
    assert case.usable and case.wrench_set.tau_m_Nm < healthy.tau_m_Nm
    ws = case.wrench_set
    rng = np.random.default_rng(3)
    for _ in range(40):  # wrenches across U_w of the case, the boundary included
        r, phi = ws.F_m_h_N * math.sqrt(rng.uniform()), rng.uniform(0.0, 2.0 * math.pi)
        F = np.array([r * math.cos(phi), r * math.sin(phi), -ws.F_z_centre_N + ws.F_m_z_N * rng.uniform(-1, 1)])
        tau = rng.normal(size=3)
        tau *= ws.tau_m_Nm * rng.uniform() ** (1 / 3) / np.linalg.norm(tau)
        out = case.allocator.allocate(F, tau)
        assert out.feasible, (F, tau, out.method)
        assert np.linalg.norm(out.thrust_vectors_N[1]) == 0.0
        assert np.linalg.norm(out.thrust_vectors_N, axis=1).max() <= airframe.vehicle.max_thrust_N + 1e-9


def test_half_thrust_limits_that_vehicle_and_the_case_is_selected_by_capacity(paper) -> None:
    airframe, model, healthy = paper
    weights = configure.mpc_weights(airframe)
    cases = {(1, f): loss_configuration(model, airframe, weights, (), 1, f, healthy) for f in (0.0, 0.5)}
    half = cases[(1, 0.5)]
    out = half.allocator.allocate(np.array([0.0, 0.0, -healthy.F_z_centre_N]), np.zeros(3))
    assert out.feasible and np.linalg.norm(out.thrust_vectors_N[1]) <= 0.5 * airframe.vehicle.max_thrust_N + 1e-9
    assert select(cases, 1, 0.65) is half and select(cases, 1, 0.25) is cases[(1, 0.0)]
    assert select(cases, 2, 0.65) is None


def test_bad_thrust_limits_are_refused(paper) -> None:
    airframe, model, _ = paper
    with pytest.raises(ValueError, match=r"thrust_limits_N must be 6 values in \[0, T_m"):
        admissible_wrench_set(model, airframe, np.full(6, 40.0))
    with pytest.raises(ValueError, match=r"thrust_fraction = 1.0 must be in \[0, 1\)"):
        thrust_limits(airframe, 1, 1.0)
    with pytest.raises(ValueError, match=r"thrust_limits_N must be 6 values"):
        Allocator(model, airframe, None, [1.0, 2.0])


def test_the_loss_report_refuses_an_unknown_vehicle() -> None:
    from mavts_controller.tools import vehicle_loss_report

    with pytest.raises(ValueError, match=r"--failed-vehicle 7: an index in \[0, 6\) or 'all'"):
        vehicle_loss_report.build("paper_6quad", "7")


def test_the_plants_motor_failure_takes_the_thrust_and_nothing_else() -> None:
    from mavts_controller.state import VehicleCommand
    from mavts_plant.disturbance import DisturbanceSample, disturbance_vector_size
    from mavts_plant.plant import commands_to_vector
    from mavts_plant.scenario import load_scenario
    from mavts_plant.study.simulator import SimulationSettings, build_plant, reset_at_start

    airframe = load_airframe("paper_6quad")
    scenario = load_scenario("paper")
    plant = build_plant(airframe, scenario, SimulationSettings())
    reset_at_start(plant, scenario.realise(0))
    hover = plant.vehicle_thrusts_N()
    R = plant.vehicle_rotations()
    commands = commands_to_vector([VehicleCommand(R[i], np.zeros(3), float(hover[i])) for i in range(6)])
    calm = DisturbanceSample.from_vector(np.zeros(disturbance_vector_size(6)), 6)
    with pytest.raises(ValueError, match=r"vehicle = 6 must be an index in \[0, 6\)"):
        plant.fail_vehicle_rotors(6, 0.0)
    with pytest.raises(ValueError, match=r"thrust_fraction = 1.5 must be in \[0, 1\]"):
        plant.fail_vehicle_rotors(0, 1.5)
    plant.fail_vehicle_rotors(2, 0.0)
    assert plant.rotor_output_scales[2].tolist() == [0.0] * 4
    for _ in range(5):  # 50 ms = 1.2 T_a
        plant.advance(commands, calm)
    thrust = plant.vehicle_thrusts_N()
    assert thrust[2] < 0.15 * hover[2]  # exp(-2 t / T_a) = 0.09 plus the delay
    assert np.allclose(np.delete(thrust, 2), np.delete(hover, 2), rtol=0.02)

"""Plant core: conservation laws, SO(3), hover, actuator, rotors, flapping, disturbances, FC law."""
from __future__ import annotations

import numpy as np
import pytest
from mavts_controller.so3 import exp_so3
from mavts_controller.state import VehicleCommand
from mavts_plant.actuator import ActuatorParams, FirstOrderDelayActuator, discretise
from mavts_plant.disturbance import DisturbanceBounds, DisturbanceGenerator
from mavts_plant.flight_controller import FlightControllerParams, mix_to_rotor_speed
from mavts_plant.plant import (Plant, PlantConfig, commands_to_vector, plant_model_from_airframe,
                               rotor_params_from_airframe)
from mavts_plant.rigid_body import (RigidBodyParams, build_free_rigid_body_step, pack_rigid_body_numeric,
                                    rigid_body_state_size)
from mavts_plant.rotor import RotorParams, flapped_thrust_direction

SEED = 20261213


@pytest.fixture(scope="module")
def model(paper_airframe):
    return plant_model_from_airframe(paper_airframe)


def _energy_and_momentum(x: np.ndarray, rb: RigidBodyParams):
    n = rb.n
    p, R0, v, w0 = x[0:3], x[3:12].reshape(3, 3), x[12:15], x[15:18]
    energy = 0.5 * rb.m_t_kg * v @ v + 0.5 * w0 @ rb.M_t_kg_m2 @ w0 - rb.m_t_kg * rb.gravity_m_s2 * p[2]
    ang_mom = [R0 @ rb.M_t_kg_m2 @ w0]
    for i in range(n):
        b = 18 + 12 * i
        R_i, w_i = x[b:b + 9].reshape(3, 3), x[b + 9:b + 12]
        energy += 0.5 * w_i @ rb.vehicle_inertia_kg_m2 @ w_i
        ang_mom.append(R_i @ rb.vehicle_inertia_kg_m2 @ w_i)
    return energy, np.array(ang_mom), rb.m_t_kg * v


def test_free_body_conserves_energy_momentum_and_stays_on_so3(model):
    rb = model.rigid_body
    n, h = rb.n, 0.001
    step = build_free_rigid_body_step(rb, h)
    rng = np.random.default_rng(SEED)
    Rs = [exp_so3(rng.normal(size=3)) for _ in range(n)]
    ws = [rng.normal(scale=3.0, size=3) for _ in range(n)]
    x = pack_rigid_body_numeric([1.0, 2.0, 3.0], exp_so3([0.3, -0.2, 0.5]), [0.5, -0.2, 0.1], [0.8, -0.6, 0.4], Rs, ws)
    assert x.size == rigid_body_state_size(n)
    e0, L0, P0 = _energy_and_momentum(x, rb)
    zeros = np.zeros(3 * n)
    steps = 3000
    for _ in range(steps):
        x = np.asarray(step(x, zeros, zeros)).ravel()
    e1, L1, P1 = _energy_and_momentum(x, rb)
    assert abs(e1 - e0) <= 1e-9 * max(1.0, abs(e0))
    np.testing.assert_allclose(L1, L0, atol=1e-9)
    # Linear momentum grows exactly by the impulse of gravity.
    np.testing.assert_allclose(P1, P0 + rb.m_t_kg * rb.gravity_m_s2 * steps * h * np.array([0, 0, 1]), atol=1e-9)
    for k in range(n + 1):
        R = x[3:12].reshape(3, 3) if k == 0 else x[18 + 12 * (k - 1): 27 + 12 * (k - 1)].reshape(3, 3)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-13)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-13)


def test_rkmk4_is_fourth_order_on_the_torque_free_top(model):
    rb = model.rigid_body
    n = rb.n
    x0 = pack_rigid_body_numeric(np.zeros(3), np.eye(3), np.zeros(3), [0.3, 2.0, 0.1], [np.eye(3)] * n,
                                 [np.array([5.0, 0.1, 3.0])] * n)
    zeros = np.zeros(3 * n)

    def run(h, t_end=0.4):
        step = build_free_rigid_body_step(rb, h)
        x = x0.copy()
        for _ in range(int(round(t_end / h))):
            x = np.asarray(step(x, zeros, zeros)).ravel()
        return x[18:27].reshape(3, 3)

    ref = run(0.0025)
    e1 = np.abs(run(0.02) - ref).max()
    e2 = np.abs(run(0.01) - ref).max()
    assert e2 < e1 / 10.0  # fourth order: ~16x; a first-order rotation update would give ~2x


def _hover_plant(paper_airframe, model, disturbance: DisturbanceBounds, law: str = "compiled",
                 actuator: ActuatorParams | None = None) -> Plant:
    cfg = PlantConfig(rotor=rotor_params_from_airframe(paper_airframe), disturbance=disturbance,
                      fc=FlightControllerParams(law=law), actuator=actuator or ActuatorParams())
    return Plant(model, cfg)


def test_hover_thrust_holds_the_load_still(paper_airframe, model):
    plant = _hover_plant(paper_airframe, model, DisturbanceBounds(0.0, 0.0, 0.0))
    n = model.n
    T = model.rigid_body.m_t_kg * paper_airframe.gravity_m_s2 / n
    plant.reset([0.0, 0.0, -5.0], np.eye(3), np.zeros(3), np.zeros(3), [np.eye(3)] * n, np.full(n, T))
    command = commands_to_vector([VehicleCommand(np.eye(3), np.zeros(3), T)] * n)
    gen = DisturbanceGenerator(DisturbanceBounds(0.0, 0.0, 0.0), n, SEED)
    for _ in range(200):  # 2 s
        plant.advance(command, gen.at(plant.t_s))
    np.testing.assert_allclose(plant.position_m(), [0.0, 0.0, -5.0], atol=1e-9)
    np.testing.assert_allclose(plant.vehicle_thrusts_N(), T, rtol=1e-12)
    assert plant.t_s == pytest.approx(2.0)


def test_disturbed_hover_stays_on_so3_and_bounded(paper_airframe, model):
    plant = _hover_plant(paper_airframe, model, DisturbanceBounds())
    n = model.n
    T = model.rigid_body.m_t_kg * paper_airframe.gravity_m_s2 / n
    plant.reset(np.zeros(3), np.eye(3), np.zeros(3), np.zeros(3), [np.eye(3)] * n, np.full(n, T))
    command = commands_to_vector([VehicleCommand(np.eye(3), np.zeros(3), T)] * n)
    gen = DisturbanceGenerator(DisturbanceBounds(), n, SEED)
    for _ in range(100):
        plant.advance(command, gen.at(plant.t_s))
    for R in [plant.rotation(), *plant.vehicle_rotations()]:
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    # The FCs keep the vehicles level against 1 rad/s^2 disturbances: attitude error well below 0.05 rad.
    for R in plant.vehicle_rotations():
        assert np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)) < 0.05
    # With no one controlling the load, it still moves only by the disturbance impulse (< 1/2 * sqrt(3) m).
    assert np.linalg.norm(plant.position_m()) < 0.5 * np.sqrt(3.0)


def test_compiled_fc_law_matches_the_core_class(paper_airframe, model):
    n = model.n
    T = model.rigid_body.m_t_kg * paper_airframe.gravity_m_s2 / n
    runs = []
    for law in ("compiled", "core"):
        plant = _hover_plant(paper_airframe, model, DisturbanceBounds(), law=law)
        plant.reset(np.zeros(3), exp_so3([0.4, 0.4, 0.0]), np.zeros(3), np.zeros(3),
                    [exp_so3([0.05, -0.02, 0.1])] * n, np.full(n, T))
        R_cmd = exp_so3([0.1, 0.05, 0.0])
        command = commands_to_vector([VehicleCommand(R_cmd, np.array([0.1, 0.0, 0.0]), T)] * n)
        gen = DisturbanceGenerator(DisturbanceBounds(), n, SEED)
        for _ in range(10):
            plant.advance(command, gen.at(plant.t_s))
        runs.append((plant.state_vector[: plant.layout.b_hat.start], plant.adaptive_estimates()))
    np.testing.assert_allclose(runs[0][0], runs[1][0], atol=1e-9)
    np.testing.assert_allclose(runs[0][1], runs[1][1], atol=1e-9)
    assert np.all(runs[0][1] > 0.0)  # the adaptive law did adapt


@pytest.mark.parametrize("T_a, tau_a", [(0.041, 0.0015), (0.021, 0.0), (0.07, 0.003)])
def test_actuator_step_response_has_the_stated_time_constant_and_delay(T_a, tau_a):
    h = 0.0005
    act = FirstOrderDelayActuator(ActuatorParams(T_a, tau_a), h)
    t = np.arange(1, 2001) * h
    y = np.array([act.step(1.0) for _ in t]).ravel()
    expected = np.where(t > tau_a, 1.0 - np.exp(-np.clip(t - tau_a, 0.0, None) / T_a), 0.0)
    np.testing.assert_allclose(y, expected, atol=1e-12)
    assert np.all(y[t <= tau_a + 1e-12] == 0.0)
    # 63.2 % at t = tau_a + T_a
    k = int(round((tau_a + T_a) / h)) - 1
    assert y[k] == pytest.approx(1.0 - np.exp(-1.0), abs=1e-9)


def test_actuator_fractional_delay_is_exact_for_zoh_input():
    # tau_a = 1.5 h: the response to a step is the continuous one sampled, although 1.5 is not whole.
    disc = discretise(ActuatorParams(0.041, 0.0015), 0.001)
    assert disc.delay_steps == 1
    assert disc.b_early > 0.0 and disc.a + disc.b_late + disc.b_early == pytest.approx(1.0)


def test_plant_rotor_speeds_follow_the_actuator_model(paper_airframe, model):
    act_params = ActuatorParams(0.041, 0.0015)
    plant = _hover_plant(paper_airframe, model, DisturbanceBounds(0.0, 0.0, 0.0), actuator=act_params)
    n = model.n
    T0 = model.rigid_body.m_t_kg * paper_airframe.gravity_m_s2 / n
    plant.reset(np.zeros(3), np.eye(3), np.zeros(3), np.zeros(3), [np.eye(3)] * n, np.full(n, T0))
    T1 = 1.2 * T0
    command = commands_to_vector([VehicleCommand(np.eye(3), np.zeros(3), T1)] * n)
    gen = DisturbanceGenerator(DisturbanceBounds(0.0, 0.0, 0.0), n, SEED)
    rotor = plant.config.rotor
    w0 = mix_to_rotor_speed(T0, np.zeros(3), rotor)
    w1 = mix_to_rotor_speed(T1, np.zeros(3), rotor)
    ref = FirstOrderDelayActuator(act_params, 0.001, initial_value=w0)
    expected = []
    for _ in range(5):
        plant.advance(command, gen.at(plant.t_s))
        for _k in range(10):
            out = ref.step(w1)
        expected.append(out)
    # Level vehicles with equal rotors: the FC adds (almost) no torque, so the rotors follow the step exactly.
    np.testing.assert_allclose(plant.rotor_speeds_rad_s()[0], expected[-1], rtol=1e-6)


def test_mixer_inverts_the_rotor_allocation_and_saturates():
    rotor = RotorParams()
    A = rotor.allocation_matrix()
    np.testing.assert_allclose(A @ rotor.mixer_matrix(), np.eye(4), atol=1e-12)
    speeds = mix_to_rotor_speed(15.0, np.array([0.1, -0.05, 0.01]), rotor)
    f = rotor.thrust_coeff_N_s2 * speeds ** 2
    np.testing.assert_allclose(A @ f, [15.0, 0.1, -0.05, 0.01], atol=1e-9)
    top = mix_to_rotor_speed(10.0 * rotor.max_vehicle_thrust_N, np.zeros(3), rotor)
    np.testing.assert_allclose(top, rotor.max_rotor_speed_rad_s)
    assert 4 * rotor.thrust_coeff_N_s2 * rotor.max_rotor_speed_rad_s ** 2 == pytest.approx(rotor.max_vehicle_thrust_N)


def test_flapping_tilts_thrust_against_the_motion():
    rotor = RotorParams(flapping_rad_per_m_s=0.01)
    d = flapped_thrust_direction(np.array([2.0, 0.0, 0.5]), rotor)
    assert np.linalg.norm(d) == pytest.approx(1.0)
    assert d[0] < 0.0 and d[1] == 0.0
    assert np.arctan2(-d[0], -d[2]) == pytest.approx(np.arctan(0.02), rel=1e-12)
    np.testing.assert_allclose(flapped_thrust_direction(np.zeros(3), rotor), [0, 0, -1])


def test_disturbance_bounds_hold_and_are_reproducible():
    bounds = DisturbanceBounds(vehicle_rad_s2=1.0, load_m_s2=0.5, load_rad_s2=2.0, vehicle_m_s2=0.3,
                               redraw_period_s=0.02)
    a, b = DisturbanceGenerator(bounds, 6, SEED), DisturbanceGenerator(bounds, 6, SEED)
    draws = [a.draw() for _ in range(2000)]
    load_t = np.array([d.load_accel_m_s2 for d in draws])
    veh_r = np.array([d.vehicle_ang_accel_rad_s2 for d in draws])
    assert np.abs(load_t).max() <= 0.5 and np.abs(load_t).max() > 0.49
    assert np.abs(np.array([d.load_ang_accel_rad_s2 for d in draws])).max() <= 2.0
    assert np.abs(veh_r).max() <= 1.0 and veh_r.shape == (2000, 6, 3)
    assert np.abs(np.array([d.vehicle_accel_m_s2 for d in draws])).max() <= 0.3
    assert abs(load_t.mean()) < 0.03  # zero-mean uniform
    np.testing.assert_array_equal(b.draw().as_vector(), draws[0].as_vector())
    # Zero-order hold: the same draw for a whole redraw period, a new one after it.
    g = DisturbanceGenerator(bounds, 6, SEED)
    s0, s1, s2 = g.at(0.0), g.at(0.01), g.at(0.02)
    assert s0 is s1 and s2 is not s1


@pytest.mark.parametrize("kwargs, field", [
    ({"step_s": 0.002}, "step_s"),
    ({"control_period_s": 0.0105}, "control period / FC period"),
    ({"fc": FlightControllerParams(rate_hz=300.0)}, "FC period / plant step"),
])
def test_plant_config_rejects_bad_timing(kwargs, field):
    with pytest.raises(ValueError, match=field):
        PlantConfig(**kwargs)


@pytest.mark.parametrize("kwargs, field", [
    ({"time_constant_s": -0.01}, "time_constant_s"),
    ({"delay_s": -1e-3}, "delay_s"),
])
def test_actuator_params_reject_bad_values(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ActuatorParams(**kwargs)


def test_mixer_gives_yaw_the_lowest_priority():
    rotor = RotorParams()
    A = rotor.allocation_matrix()
    # A yaw demand far beyond the 8 mm lever of the drag torque: thrust and roll/pitch are kept,
    # yaw is reduced but keeps its sign.
    speeds = mix_to_rotor_speed(20.0, np.array([0.2, -0.1, 5.0]), rotor)
    wrench = A @ (rotor.thrust_coeff_N_s2 * speeds ** 2)
    np.testing.assert_allclose(wrench[:3], [20.0, 0.2, -0.1], atol=1e-9)
    assert 0.0 < wrench[3] < 5.0
    # Roll/pitch beyond the range at full thrust: the common offset trades thrust for roll.
    speeds = mix_to_rotor_speed(rotor.max_vehicle_thrust_N, np.array([0.5, 0.0, 0.0]), rotor)
    wrench = A @ (rotor.thrust_coeff_N_s2 * speeds ** 2)
    assert wrench[1] == pytest.approx(0.5, abs=1e-9)
    assert wrench[0] < rotor.max_vehicle_thrust_N
    assert np.all(speeds <= rotor.max_rotor_speed_rad_s + 1e-9)


def test_adaptive_estimate_is_projected_onto_its_bound(paper_airframe, model):
    n = model.n
    T = model.rigid_body.m_t_kg * paper_airframe.gravity_m_s2 / n
    bound = 0.5
    cfg = PlantConfig(rotor=rotor_params_from_airframe(paper_airframe), disturbance=DisturbanceBounds(),
                      fc=FlightControllerParams(b_hat_max_rad_s2=bound))
    plant = Plant(model, cfg)
    plant.reset(np.zeros(3), np.eye(3), np.zeros(3), np.zeros(3), [np.eye(3)] * n, np.full(n, T))
    # A commanded attitude 0.5 rad away drives the estimate up fast (26); the projection caps it.
    command = commands_to_vector([VehicleCommand(exp_so3([0.5, 0.0, 0.0]), np.zeros(3), T)] * n)
    gen = DisturbanceGenerator(DisturbanceBounds(), n, SEED)
    for _ in range(50):
        plant.advance(command, gen.at(plant.t_s))
    b = plant.adaptive_estimates()
    assert np.all(b <= bound + 1e-12) and np.all(b == pytest.approx(bound))

"""Inner loop (22)-(26): convergence from 170 deg, disturbance rejection, CasADi twin."""
import numpy as np
import pytest
from mavts_controller.attitude_control import AdaptiveAttitudeController, attitude_law, attitude_law_casadi
from mavts_controller.so3 import exp_so3, rotation_angle
from mavts_controller.state import VehicleCommand

SEED = 3
DT_S = 1e-3


def _simulate(R0, w0, command_fn, t_end_s, disturbance_fn, airframe):
    """Rigid body (11) under the controller, Lie-Euler on SO(3) at 1 kHz."""
    M = airframe.vehicle.inertia_kg_m2
    Minv = np.linalg.inv(M)
    ctrl = AdaptiveAttitudeController(M, airframe.attitude_gains)
    R, w = R0.copy(), w0.copy()
    log = []
    for k in range(int(round(t_end_s / DT_S))):
        t = k * DT_S
        cmd = command_fn(t)
        tau = ctrl.update(R, w, cmd, DT_S)
        wdot = Minv @ (tau - np.cross(w, M @ w)) + disturbance_fn(t)
        R = R @ exp_so3(w * DT_S)
        w = w + DT_S * wdot
        log.append((t, rotation_angle(cmd.rotation_cmd.T @ R), np.linalg.norm(w), ctrl.b_a_hat))
    return np.array(log), ctrl


def test_converges_from_170_degrees(paper_airframe):
    a = paper_airframe
    R_d = exp_so3([0.1, -0.2, 0.3])
    R0 = R_d @ exp_so3(np.deg2rad(170.0) * np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0))
    cmd = VehicleCommand(R_d, np.zeros(3), 10.0)
    log, _ = _simulate(R0, np.zeros(3), lambda t: cmd, 4.0, lambda t: np.zeros(3), a)
    assert log[0, 1] == pytest.approx(np.deg2rad(170.0), abs=1e-6)
    assert log[-1, 1] < 1e-3
    # Psi = 1 - cos(angle) never increases (up to integration error) in the disturbance-free case.
    psi = 1.0 - np.cos(log[:, 1])
    assert np.all(np.diff(psi) < 1e-6)


@pytest.mark.slow  # two 6 s simulations at 1 kHz in Python
def test_rejects_bounded_disturbance_and_adapts(paper_airframe):
    a = paper_airframe
    rng = np.random.default_rng(SEED)
    b_a = a.disturbance_bounds.b_a_rad_s2
    # Piecewise-constant U(-1, 1) per component, redrawn every 50 ms, plus a constant bias.
    draws = rng.uniform(-1.0, 1.0, size=(200, 3))
    bias = np.array([0.8, -0.8, 0.5])

    def dist(t):
        d = 0.5 * draws[int(t / 0.05)] + bias
        return d * min(1.0, b_a / np.linalg.norm(d))

    def command(t):  # a slowly rotating set-point with its rate feed-forward
        rate = np.array([0.0, 0.0, 0.5])
        return VehicleCommand(exp_so3(rate * t), rate, 10.0)

    log, ctrl = _simulate(np.eye(3), np.zeros(3), command, 6.0, dist, a)
    late = log[log[:, 0] > 3.0]
    assert np.max(late[:, 1]) < np.deg2rad(0.5)
    assert ctrl.b_a_hat > 0.0
    # Without the adaptive term the same disturbance leaves a larger error.
    gains_no_adapt = type(a.attitude_gains)(**{**a.attitude_gains.__dict__, "kappa1": 1e9})
    a2 = type(a)(**{**a.__dict__, "attitude_gains": gains_no_adapt})
    log2, _ = _simulate(np.eye(3), np.zeros(3), command, 6.0, dist, a2)
    assert np.max(log2[log2[:, 0] > 3.0, 1]) > np.max(late[:, 1])


def test_casadi_twin_equals_numpy_law(paper_airframe):
    a = paper_airframe
    f = attitude_law_casadi(a.vehicle.inertia_kg_m2, a.attitude_gains)
    rng = np.random.default_rng(SEED)
    for _ in range(5):
        R, R_d = exp_so3(rng.normal(size=3)), exp_so3(rng.normal(size=3))
        w, wd, wdd = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        b = abs(rng.normal())
        ref = attitude_law(R, w, R_d, wd, wdd, b, a.vehicle.inertia_kg_m2, a.attitude_gains)
        tau, bdot = f(R, w, R_d, wd, wdd, b)
        np.testing.assert_allclose(np.array(tau).ravel(), ref.torque_Nm, rtol=1e-12, atol=1e-12)
        assert float(bdot) == pytest.approx(ref.b_a_hat_dot, rel=1e-12)


def test_reset_and_bad_input(paper_airframe):
    a = paper_airframe
    ctrl = AdaptiveAttitudeController(a.vehicle.inertia_kg_m2, a.attitude_gains)
    cmd = VehicleCommand(exp_so3([0.5, 0, 0]), np.zeros(3), 5.0)
    ctrl.update(np.eye(3), np.array([1.0, 0, 0]), cmd, 0.01)
    assert ctrl.b_a_hat > 0.0
    ctrl.reset()
    assert ctrl.b_a_hat == 0.0
    with pytest.raises(ValueError, match="dt_s must be > 0"):
        ctrl.update(np.eye(3), np.zeros(3), cmd, 0.0)
    with pytest.raises(ValueError, match="b_a_hat_initial"):
        AdaptiveAttitudeController(a.vehicle.inertia_kg_m2, a.attitude_gains, -1.0)

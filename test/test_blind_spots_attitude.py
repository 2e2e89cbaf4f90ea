"""The inner loop against the paper's equations written out here: (22), (23), (25) and the adaptive law (26)."""
from __future__ import annotations

import numpy as np
import pytest
from mavts_controller.airframe import AttitudeGains
from mavts_controller.attitude_control import AdaptiveAttitudeController, attitude_law
from mavts_controller.so3 import exp_so3
from mavts_controller.state import VehicleCommand

SEED = 26
# distinct widths and rates, so that a law using eps for eps1 (or kappa1 for gamma1) gives another number
GAINS = AttitudeGains(k_i1=2.0, k_i2=3.0, eps=0.05, eps1=0.4, kappa1=0.7, gamma1=0.3)
INERTIA = np.diag([0.02, 0.03, 0.05]) + 0.002 * (np.ones((3, 3)) - np.eye(3))


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def unskew(S: np.ndarray) -> np.ndarray:
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def random_case(rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    R, R_d = exp_so3(rng.uniform(-1.5, 1.5, 3)), exp_so3(rng.uniform(-1.5, 1.5, 3))
    omega, omega_d, omega_d_dot = (rng.uniform(-2.0, 2.0, 3) for _ in range(3))
    return R, omega, R_d, omega_d, omega_d_dot


def rate_error(R: np.ndarray, omega: np.ndarray, R_d: np.ndarray, omega_d: np.ndarray) -> np.ndarray:
    """omega_tilde = omega - (Q omega_d + k_i1 e_R), Q = R^T R_d, e_R = (Q - Q^T)^vee / 2: (22)-(23)."""
    Q = R.T @ R_d
    return omega - (Q @ omega_d + GAINS.k_i1 * 0.5 * unskew(Q - Q.T))


@pytest.mark.parametrize("b_hat", [0.0, 0.8, 5.0])
def test_the_adaptive_rate_is_26(b_hat: float) -> None:
    rng = np.random.default_rng(SEED)
    for _ in range(20):
        R, omega, R_d, omega_d, omega_d_dot = random_case(rng)
        out = attitude_law(R, omega, R_d, omega_d, omega_d_dot, b_hat, INERTIA, GAINS)
        w_t = rate_error(R, omega, R_d, omega_d)
        expected = float(w_t @ np.tanh(w_t / GAINS.eps1)) / GAINS.kappa1 - GAINS.gamma1 * b_hat
        assert float(out.b_a_hat_dot) == pytest.approx(expected, rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(out.rate_error_rad_s, w_t, rtol=0, atol=1e-12)


def test_the_leak_pulls_the_estimate_down_when_the_rate_error_is_zero() -> None:
    R = exp_so3([0.3, -0.2, 0.1])
    omega_d = np.array([0.4, -0.1, 0.2])
    omega = omega_d.copy()  # R = R_d: e_R = 0, omega_r = omega_d, omega_tilde = 0
    out = attitude_law(R, omega, R, omega_d, np.zeros(3), 2.0, INERTIA, GAINS)
    assert float(out.b_a_hat_dot) == pytest.approx(-GAINS.gamma1 * 2.0, abs=1e-12)


def test_the_torque_is_25() -> None:
    rng = np.random.default_rng(SEED + 1)
    for _ in range(20):
        R, omega, R_d, omega_d, omega_d_dot = random_case(rng)
        b_hat = rng.uniform(0.0, 3.0)
        Q = R.T @ R_d
        dQ = -skew(omega) @ Q + Q @ skew(omega_d)
        de_R = 0.5 * unskew(dQ - dQ.T)
        domega_r = dQ @ omega_d + Q @ omega_d_dot + GAINS.k_i1 * de_R
        w_t = rate_error(R, omega, R_d, omega_d)
        accel = domega_r - GAINS.k_i2 * w_t - b_hat * np.tanh(w_t / GAINS.eps)
        expected = INERTIA @ accel + np.cross(omega, INERTIA @ omega)
        out = attitude_law(R, omega, R_d, omega_d, omega_d_dot, b_hat, INERTIA, GAINS)
        np.testing.assert_allclose(out.torque_Nm, expected, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out.attitude_error, 0.5 * unskew(Q - Q.T), rtol=0, atol=1e-12)


def test_the_estimate_is_integrated_by_euler_and_kept_non_negative() -> None:
    ctrl = AdaptiveAttitudeController(INERTIA, GAINS, b_a_hat_initial=0.5)
    R = exp_so3([0.2, 0.1, -0.3])
    command = VehicleCommand(exp_so3([0.0, 0.4, 0.0]), np.array([0.1, 0.0, 0.2]), 10.0)
    omega = np.array([1.0, -0.5, 0.3])
    w_t = rate_error(R, omega, command.rotation_cmd, command.body_rate_cmd_rad_s)
    rate = float(w_t @ np.tanh(w_t / GAINS.eps1)) / GAINS.kappa1 - GAINS.gamma1 * 0.5
    ctrl.update(R, omega, command, 0.01)
    assert ctrl.b_a_hat == pytest.approx(0.5 + 0.01 * rate, rel=1e-12)
    # at rest on the command only the leak acts: a step longer than 1/gamma1 would go negative, clipped to 0
    at_rest = AdaptiveAttitudeController(INERTIA, GAINS, b_a_hat_initial=1.0)
    at_rest.update(R, np.zeros(3), VehicleCommand(R, np.zeros(3), 10.0), 2.0 / GAINS.gamma1)
    assert at_rest.b_a_hat == 0.0
    at_rest.reset()
    assert at_rest.b_a_hat == 1.0 and at_rest.last is None


def test_the_compiled_law_answers_by_its_input_and_output_names() -> None:
    """A compiled plant calls the Function by name: every input and output name is part of its interface."""
    from mavts_controller.attitude_control import attitude_law_casadi

    law = attitude_law_casadi(INERTIA, GAINS)
    assert law.name() == "attitude_law"
    R, omega, R_d, omega_d, omega_d_dot = random_case(np.random.default_rng(SEED + 2))
    out = law(R=R, omega=omega, R_d=R_d, omega_d=omega_d, omega_d_dot=omega_d_dot, b_a_hat=0.7)
    assert set(out) == {"torque_Nm", "b_a_hat_dot"}
    expected = attitude_law(R, omega, R_d, omega_d, omega_d_dot, 0.7, INERTIA, GAINS)
    np.testing.assert_allclose(np.asarray(out["torque_Nm"]).ravel(), expected.torque_Nm, rtol=1e-10, atol=1e-12)
    assert float(out["b_a_hat_dot"]) == pytest.approx(float(expected.b_a_hat_dot), rel=1e-10)


def test_the_controller_keeps_its_last_evaluation_and_refuses_a_bad_inertia() -> None:
    ctrl = AdaptiveAttitudeController(INERTIA, GAINS)
    assert ctrl.last is None
    R = exp_so3([0.1, 0.0, 0.2])
    command = VehicleCommand(np.eye(3), np.zeros(3), 10.0)
    torque = ctrl.update(R, np.array([0.2, 0.1, 0.0]), command, 0.01)
    assert ctrl.last is not None
    np.testing.assert_array_equal(ctrl.last.torque_Nm, torque)
    with pytest.raises(ValueError, match=r"inertia_kg_m2 must have shape \(3, 3\), got \(2, 2\)"):
        AdaptiveAttitudeController(np.eye(2), GAINS)

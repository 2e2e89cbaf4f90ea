"""Baseline (paper 5.2, ours): reaches the goal on the nominal model, ignores the obstacle."""
import math

import numpy as np
import pytest
from mavts_controller.baseline import BaselineController, BaselineGains
from mavts_controller.so3 import attitude_error, exp_so3
from mavts_controller.state import LoadReference, LoadState
from support.paper import PAPER_GOAL_ROTATION

DT_S = 0.02
E3 = np.array([0.0, 0.0, 1.0])


def _run(ctrl, p0, R0, goal, t_end_s, disturbance=None):
    m = ctrl.model
    p, R, v, w = p0.copy(), R0.copy(), np.zeros(3), np.zeros(3)
    log = []
    for k in range(int(t_end_s / DT_S)):
        t = k * DT_S
        out = ctrl.step(LoadState(p, R, v, w), [], goal, t)
        u = ctrl.model.B @ out.thrust_vectors_N.ravel()  # perfect inner loop: the allocated wrench acts
        d_t, d_r = (np.zeros(3), np.zeros(3)) if disturbance is None else disturbance(t)
        v_dot = m.gravity_m_s2 * E3 + R @ u[:3] / m.m_t_kg + d_t
        w_dot = m.M_t_inv @ (u[3:] - np.cross(w, m.M_t_kg_m2 @ w)) + d_r
        p, v = p + DT_S * v, v + DT_S * v_dot
        R, w = R @ exp_so3(DT_S * w), w + DT_S * w_dot
        log.append((t, *p, np.linalg.norm(attitude_error(R, goal.rotation)), out.diagnostics.allocation_feasible, R[2, 2]))
    return np.array(log), out


def test_reaches_goal_straight_through_the_obstacle(paper_airframe):
    a = paper_airframe
    ctrl = BaselineController(a)
    p0 = np.array([2.5, 0.5, 10.5])
    R0 = exp_so3(0.4 * np.array([1.0, 1.0, 0.0]))
    goal = LoadReference(np.zeros(3), PAPER_GOAL_ROTATION)
    rng = np.random.default_rng(61)
    draws = rng.uniform(-1, 1, size=(4000, 6))
    log, out = _run(ctrl, p0, R0, goal, 25.0, lambda t: (draws[int(t / 0.1), :3], draws[int(t / 0.1), 3:]))
    assert np.linalg.norm(log[-1, 1:4]) < 0.3
    assert np.mean(log[log[:, 0] > 20.0, 4]) < 0.1  # disturbance-limited attitude error
    # No constraint handling: it passes through the paper's obstacle (radius 1.5 m at p0(0)/2).
    dist = np.linalg.norm(log[:, 1:4] - p0 / 2, axis=1)
    assert dist.min() < 1.5
    # ... and rotates straight through the level attitude, leaving the tilt band 0.8..0.85.
    assert log[:, 6].max() > 0.95
    assert len(out.commands) == 6
    assert all(c.thrust_N <= a.vehicle.max_thrust_N + 1e-9 for c in out.commands)
    assert math.isnan(out.diagnostics.mpc_t_s) and out.tube is None


def test_wrench_law_signs(prototype_airframe):
    ctrl = BaselineController(prototype_airframe)
    goal = LoadReference(np.zeros(3), np.eye(3))
    F, tau = ctrl.wrench(LoadState(np.zeros(3), np.eye(3), np.zeros(3), np.zeros(3)), goal)
    np.testing.assert_allclose(F, -ctrl.model.weight_N * E3, atol=1e-12)  # hover
    np.testing.assert_allclose(tau, 0.0, atol=1e-12)
    F, tau = ctrl.wrench(LoadState(np.array([1.0, 0, 0]), exp_so3([0.1, 0, 0]), np.zeros(3), np.zeros(3)), goal)
    assert F[0] < 0.0 and tau[0] < 0.0  # pushes back towards the goal in both


def test_bad_gains():
    with pytest.raises(ValueError, match="BaselineGains.kp_1_s2 must be finite and > 0"):
        BaselineGains(kp_1_s2=0.0)

"""Baseline controller for the comparison of paper sec. 5.2 (ours; the paper's
"(24)-(31) in [42]" is not available).

A geometric PD controller on SE(3) that drives the load straight to the goal,
with the same allocation (:mod:`allocation`) and inner loop as Algorithm 1
and no constraint handling (no obstacles, no tilt band, no rate or input
limits in the law: the allocator's graceful saturation is all that bounds
the thrusts, as the paper notes for its baseline).

Law (system COM, goal ``(p_d, R_d)`` at rest)
---------------------------------------------
``a_d = -kp (p0 - p_d) - kd v0 - ki int(p0 - p_d) dt``  [m/s^2; {E}]
(the integral, active within ``INTEGRATION_RADIUS_M`` of the goal and clamped to
``INTEGRAL_LIMIT_M_S``, removes the steady offset a
thrust deficit of the real vehicles would leave; a PD alone sags by
``deficit/(kp m_t)``)
``F_0d = m_t R0^T (a_d - g e3)``  (cancels gravity, (20))
``tau_0d = kR M_t e - kw M_t omega0 + omega0 x M_t omega0`` with
``e = attitude_error(R0, R_d)`` (paper sign, = -e_Lee), so that near the goal
``M_t (de_Lee)'' = -kR M_t e_Lee - kw M_t (de_Lee)'``: critically damped
second-order loops of natural frequencies ``POSITION_BANDWIDTH_RAD_S`` and
``ATTITUDE_BANDWIDTH_RAD_S`` (tuned on the nominal model: fastest position
loop whose initial demand for the paper's 10 m start stays near the
vehicles' thrust; attitude about 7x faster than position and below the
inner loop's bandwidth k_i1 = 10 rad/s).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from mavts_controller.airframe import Airframe, build_system_model
from mavts_controller.algorithm_output import BODY_RATE_FEEDFORWARD
from mavts_controller.allocation import Allocator, vehicle_commands
from mavts_controller.so3 import attitude_error
from mavts_controller.state import LoadReference, LoadState, VehicleCommand, VehicleState

POSITION_BANDWIDTH_RAD_S = 0.6
POSITION_INTEGRAL_GAIN_1_S3 = 0.1  # slow: a tenth of kp per second
INTEGRAL_LIMIT_M_S = 6.0  # anti wind-up bound on |int (p0 - p_d) dt| [m s]
INTEGRATION_RADIUS_M = 2.0  # integrate only this close to the goal (no wind-up on the way)
ATTITUDE_BANDWIDTH_RAD_S = 4.0
DAMPING_RATIO = 1.0
E3 = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class BaselineGains:
    """PD gains of the baseline (accelerations per error)."""

    kp_1_s2: float = POSITION_BANDWIDTH_RAD_S**2
    kd_1_s: float = 2.0 * DAMPING_RATIO * POSITION_BANDWIDTH_RAD_S
    kR_1_s2: float = ATTITUDE_BANDWIDTH_RAD_S**2
    kw_1_s: float = 2.0 * DAMPING_RATIO * ATTITUDE_BANDWIDTH_RAD_S
    ki_1_s3: float = POSITION_INTEGRAL_GAIN_1_S3

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if not (math.isfinite(v) and (v > 0.0 or (name == "ki_1_s3" and v == 0.0))):
                raise ValueError(f"BaselineGains.{name} must be finite and > 0, got {v}")


@dataclass(frozen=True)
class BaselineDiagnostics:
    """Per-step diagnostics of the baseline (a subset of Algorithm 1's names)."""

    t_s: float
    mpc_t_s: float  # NaN: no MPC
    mpc_status: str
    fallback: str
    force_N: np.ndarray
    torque_Nm: np.ndarray
    allocation_feasible: bool
    allocation_residual: float
    position_error_m: float
    attitude_error: float
    tilt_cos: float
    rate_rad_s: float


@dataclass(frozen=True)
class BaselineOutput:
    """Same shape as ``algorithm_output.ControlOutput``; no nominal, no tube."""

    commands: list[VehicleCommand]
    nominal: Any
    tube: Any
    diagnostics: BaselineDiagnostics
    thrust_vectors_N: np.ndarray


class BaselineController:
    """Geometric PD straight to the goal; ``step()`` like ``TubeMpcController.step``."""

    def __init__(self, airframe: Airframe, gains: BaselineGains | None = None) -> None:
        self.airframe = airframe
        self.model = build_system_model(airframe)
        self.gains = gains or BaselineGains()
        self.allocator = Allocator(self.model, airframe)
        self._previous: tuple[float, list[VehicleCommand]] | None = None
        self._integral_m_s = np.zeros(3)

    def reset(self) -> None:
        """Forget the previous commands (body-rate finite difference) and the integral."""
        self._previous = None
        self._integral_m_s = np.zeros(3)

    def wrench(self, load_state: LoadState, reference: LoadReference) -> tuple[np.ndarray, np.ndarray]:
        """Commanded wrench (F_0d [N], tau_0d [N m]) in {F_c}."""
        g = self.gains
        m = self.model
        R0 = load_state.rotation
        a_d = (
            -g.kp_1_s2 * (load_state.position_m - reference.position_m)
            - g.kd_1_s * load_state.velocity_m_s
            - g.ki_1_s3 * self._integral_m_s
        )
        F = m.m_t_kg * (R0.T @ (a_d - m.gravity_m_s2 * E3))
        w = load_state.angular_velocity_rad_s
        M = m.M_t_kg_m2
        e = attitude_error(R0, reference.rotation)
        tau = M @ (g.kR_1_s2 * e - g.kw_1_s * w) + np.cross(w, M @ w)
        return F, tau

    def step(
        self, load_state: LoadState, vehicle_states: Sequence[VehicleState], reference: LoadReference, t_s: float
    ) -> BaselineOutput:
        """Commands for this tick (the caller calls it at the feedback rate)."""
        del vehicle_states  # open loop in the vehicles' attitude, as Algorithm 1
        prev = self._previous
        err = load_state.position_m - reference.position_m
        if prev is not None and t_s > prev[0] and float(np.linalg.norm(err)) < INTEGRATION_RADIUS_M:
            self._integral_m_s = self._integral_m_s + (t_s - prev[0]) * (load_state.position_m - reference.position_m)
            norm = float(np.linalg.norm(self._integral_m_s))
            if norm > INTEGRAL_LIMIT_M_S:
                self._integral_m_s *= INTEGRAL_LIMIT_M_S / norm
        F, tau = self.wrench(load_state, reference)
        alloc = self.allocator.allocate(F, tau)
        R0 = load_state.rotation
        yaw = math.atan2(R0[1, 0], R0[0, 0])
        if BODY_RATE_FEEDFORWARD and prev is not None and t_s - prev[0] > 0.0:  # same policy as Algorithm 1
            commands = vehicle_commands(alloc, R0, yaw, prev[1], t_s - prev[0])
        else:
            commands = vehicle_commands(alloc, R0, yaw)
        self._previous = (float(t_s), commands)
        diag = BaselineDiagnostics(
            t_s=float(t_s),
            mpc_t_s=math.nan,
            mpc_status="baseline",
            fallback="none",
            force_N=F,
            torque_Nm=tau,
            allocation_feasible=alloc.feasible,
            allocation_residual=float(np.linalg.norm(alloc.residual)),
            position_error_m=float(np.linalg.norm(load_state.position_m - reference.position_m)),
            attitude_error=float(np.linalg.norm(attitude_error(R0, reference.rotation))),
            tilt_cos=float(R0[2, 2]),
            rate_rad_s=float(np.linalg.norm(load_state.angular_velocity_rad_s)),
        )
        return BaselineOutput(commands, None, None, diag, alloc.thrust_vectors_N)

"""Sets and allocation for a system that lost (part of) one vehicle, computed before flight.

A vehicle that loses its rotors stays on its joint: m_t, M_t, w_c and the nominal dynamics
(21) are unchanged, only its thrust set U_T shrinks (T_m -> f T_m; f = 0 for lost rotors,
0.5 for half thrust). For every vehicle k and every fraction f this module derives, once:

* U_w of Lemma 1 for that thrust set (``wrench_set.admissible_wrench_set`` with per-vehicle
  limits: the same force cylinder, the torque radius the remaining sets still cover), never
  larger than the healthy one;
* the tube of Prop. 2 for it (``tube.compute_tube``; the disturbance budget keeps all n
  vehicles at T_m, so the tube is not smaller than it has to be), the tightened sets (43)-(44),
  the terminal levels and the NMPC's ``MpcConstraints``: plain numbers that
  ``NominalMpc.set_constraints`` puts into the parameter vector, no rebuild;
* an ``Allocator`` with the per-vehicle limits (the failed vehicle gets no thrust).

A configuration that cannot exist (the force cylinder out of reach, an empty tightened set) is
kept with ``error`` saying why: the controller then has nothing to switch to for that case,
and the model report shows it.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from mavts_controller.airframe import Airframe, SystemModel
from mavts_controller.allocation import Allocator
from mavts_controller.mpc import configure
from mavts_controller.mpc.types import MpcConstraints, MpcWeights, Obstacle
from mavts_controller.terminal import terminal_levels
from mavts_controller.tube import TubeRadii, compute_tube
from mavts_controller.wrench_set import WrenchSet, admissible_wrench_set

DEFAULT_FRACTIONS = (0.0, 0.5)
"""Thrust left to a failed vehicle in the precomputed cases: rotors lost, half thrust."""


@dataclass(frozen=True)
class LossConfiguration:
    """Everything the controller switches to when vehicle ``vehicle`` keeps ``thrust_fraction``.

    Attributes
    ----------
    vehicle, thrust_fraction : the case.
    thrust_limits_N : (n,) T_m per vehicle [N].
    wrench_set, tube, tightened, constraints, allocator : as in ``TubeMpcController``; None
        when ``error`` is set.
    eps_r, eps_t : terminal levels (Props. 3-4) of the tightened set.
    error : why the case has no configuration ("" when it has one).
    build_s : time to derive it [s].
    """

    vehicle: int
    thrust_fraction: float
    thrust_limits_N: np.ndarray
    wrench_set: WrenchSet | None
    tube: TubeRadii | None
    tightened: configure.TightenedNumbers | None
    constraints: MpcConstraints | None
    allocator: Allocator | None
    eps_r: float
    eps_t: float
    error: str
    build_s: float

    @property
    def usable(self) -> bool:
        return not self.error


def thrust_limits(airframe: Airframe, vehicle: int, thrust_fraction: float) -> np.ndarray:
    """(n,) T_m per vehicle with ``vehicle`` at ``thrust_fraction`` of it [N]."""
    if not (0 <= vehicle < airframe.n):
        raise ValueError(f"vehicle = {vehicle} must be in [0, {airframe.n})")
    if not 0.0 <= thrust_fraction < 1.0:
        raise ValueError(f"thrust_fraction = {thrust_fraction} must be in [0, 1)")
    limits = np.full(airframe.n, airframe.vehicle.max_thrust_N)
    limits[vehicle] *= thrust_fraction
    return limits


def loss_configuration(model: SystemModel, airframe: Airframe, weights: MpcWeights,
                       obstacles: tuple[Obstacle, ...], vehicle: int, thrust_fraction: float,
                       healthy: WrenchSet) -> LossConfiguration:
    """Derive one case (see the module docstring); ``healthy`` is the all-vehicle U_w."""
    start = time.perf_counter()
    limits = thrust_limits(airframe, vehicle, thrust_fraction)
    partial: dict[str, Any] = {"wrench_set": None, "tube": None, "tightened": None, "constraints": None,
                               "allocator": None, "eps_r": float("nan"), "eps_t": float("nan")}
    try:
        ws = admissible_wrench_set(model, airframe, limits)
        # fewer thrust can cover no more torque: a larger value is the sampled search's error
        ws = WrenchSet(ws.F_m_h_N, ws.F_m_z_N, min(ws.tau_m_Nm, healthy.tau_m_Nm), ws.F_z_centre_N)
        partial["wrench_set"] = ws
        tube = compute_tube(model, airframe, ws)
        partial["tube"] = tube
        tight = configure.tightened_numbers(model, airframe, ws, tube)
        partial["tightened"] = tight
        eps_r, eps_t = terminal_levels(model, airframe, ws, tube, tight, weights)
        partial.update(eps_r=eps_r, eps_t=eps_t)
        partial["constraints"] = configure.mpc_constraints(airframe, tight, eps_r, eps_t, obstacles)
        partial["allocator"] = Allocator(model, airframe, ws, limits)
        error = ""
    except ValueError as exc:
        error = str(exc)
        partial["constraints"] = partial["allocator"] = None
    return LossConfiguration(vehicle=vehicle, thrust_fraction=float(thrust_fraction), thrust_limits_N=limits,
                             error=error, build_s=time.perf_counter() - start, **partial)


def loss_configurations(model: SystemModel, airframe: Airframe, weights: MpcWeights,
                        obstacles: tuple[Obstacle, ...], healthy: WrenchSet,
                        fractions: tuple[float, ...] = DEFAULT_FRACTIONS
                        ) -> dict[tuple[int, float], LossConfiguration]:
    """Every single-vehicle case: n vehicles x ``fractions``, keyed ``(vehicle, fraction)``."""
    return {(k, float(f)): loss_configuration(model, airframe, weights, obstacles, k, f, healthy)
            for k in range(airframe.n) for f in fractions}


def select(configurations: dict[tuple[int, float], LossConfiguration], vehicle: int,
           capacity: float) -> LossConfiguration | None:
    """The usable case of ``vehicle`` with the largest fraction not above ``capacity`` (conservative)."""
    cases = sorted((c for (k, f), c in configurations.items() if k == vehicle and f <= capacity + 1e-9
                    and c.usable), key=lambda c: c.thrust_fraction)
    return cases[-1] if cases else None

"""The NMPC never adopts a plan with a NaN or an infinity, whichever element and whichever start."""
from __future__ import annotations

import math

import numpy as np
import pytest
from mavts_controller.mpc import model as nm
from mavts_controller.mpc.nominal_mpc import NominalMpc
from mavts_controller.mpc.solver import BackendResult
from test_nmpc import GOAL, MODEL, NO_BUDGET, constraints, start_state, weights


class CorruptingBackend:
    """The real back end, whose answers claim success with ``value`` written at ``index`` while armed."""

    def __init__(self, backend: object, value: float, index: int) -> None:
        self.backend, self.value, self.index, self.armed = backend, value, index, True

    def __getattr__(self, name: str) -> object:
        return getattr(self.backend, name)

    def solve(self, *args: object) -> BackendResult:
        result = self.backend.solve(*args)
        if not self.armed:
            return result
        w = np.array(result.w, dtype=float)
        w[self.index] = self.value
        return BackendResult(w, True, "converged", result.iterations, result.cost)


@pytest.fixture(scope="module")
def mpc() -> NominalMpc:
    return NominalMpc(MODEL, constraints(), weights(), NO_BUDGET)


def corrupt(mpc: NominalMpc, value: float, index: int) -> CorruptingBackend:
    mpc.backend = CorruptingBackend(getattr(mpc.backend, "backend", mpc.backend), value, index)
    return mpc.backend


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("where", ["first", "last"])
def test_a_cold_start_with_one_bad_element_falls_back_to_the_terminal_law(mpc: NominalMpc, value: float,
                                                                          where: str) -> None:
    mpc.reset()
    # "first": the element right after x_0 (x_0 itself is overwritten by the measured state on adoption)
    backend = corrupt(mpc, value, -1 if where == "last" else mpc.layout.x_index(0).stop)
    x = start_state()
    try:
        sol = mpc.solve(x, GOAL, 0.0)
    finally:
        backend.armed = False
    assert not sol.success and sol.status == "non_finite_solution" and sol.fallback == "terminal_controller"
    assert np.isfinite(sol.states).all() and np.isfinite(sol.inputs).all()
    np.testing.assert_allclose(sol.inputs[0], mpc.terminal_input(x, GOAL.position_m, GOAL.rotation), atol=1e-9)
    assert sol.extra["failures_in_row"] == 1


def test_a_warm_solve_with_a_nan_keeps_the_shifted_previous_plan(mpc: NominalMpc) -> None:
    mpc.reset()
    backend = corrupt(mpc, math.nan, -1)
    backend.armed = False
    x = start_state()
    good = mpc.solve(x, GOAL, 0.0)
    assert good.success and good.fallback == "none"
    x1 = nm.rk4_numpy(x, good.inputs[0], 0.1, MODEL.m_t_kg, np.asarray(MODEL.M_t_kg_m2), MODEL.gravity_m_s2)
    backend.armed = True
    try:
        bad = mpc.solve(x1, GOAL, 0.1)
    finally:
        backend.armed = False
    assert not bad.success and bad.status == "non_finite_solution" and bad.fallback == "shifted_previous"
    np.testing.assert_allclose(bad.inputs[:-1], good.inputs[1:], atol=1e-9)
    assert np.isfinite(bad.states).all() and np.isfinite(bad.slacks).all()
    recovered = mpc.solve(x1, GOAL, 0.2)
    assert recovered.success and recovered.fallback == "none" and recovered.extra["failures_in_row"] == 0


def test_admissibility_uses_the_inflated_obstacle_and_closed_bounds(mpc: NominalMpc) -> None:
    """A start inside radius + inflation is refused even outside the bare sphere; the band and rate bound are closed."""
    c = mpc.constraints
    ob = c.obstacles[0]
    R = nm.rotation_of(start_state())
    lo, hi = c.tilt_cos_min, c.tilt_cos_max
    direction = np.array([1.0, 0.0, 0.0])
    between = ob.centre_m + (ob.radius_m + 0.5 * c.obstacle_inflation_m) * direction
    with pytest.raises(ValueError, match=r"x0.position_m: distance .* bound > "):
        mpc.check_admissible(nm.pack_state(between, R, np.zeros(3), np.zeros(3)), "x0", tilt_band=(-1.0, 1.0))
    on_surface = ob.centre_m + (ob.radius_m + c.obstacle_inflation_m - 1e-9) * direction
    with pytest.raises(ValueError, match="obstacle 0"):
        mpc.check_admissible(nm.pack_state(on_surface, R, np.zeros(3), np.zeros(3)), "x0", tilt_band=(-1.0, 1.0))
    clear = ob.centre_m + (ob.radius_m + c.obstacle_inflation_m + 1e-6) * direction
    level_in_band = np.array([[1.0, 0.0, 0.0], [0.0, lo, -math.sqrt(1 - lo * lo)], [0.0, math.sqrt(1 - lo * lo), lo]])
    mpc.check_admissible(nm.pack_state(clear, level_in_band, np.zeros(3), np.zeros(3)), "x0")  # tilt on lo
    top = np.array([[1.0, 0.0, 0.0], [0.0, hi, -math.sqrt(1 - hi * hi)], [0.0, math.sqrt(1 - hi * hi), hi]])
    on_rate = np.array([0.0, 0.0, c.omega_max_rad_s])
    mpc.check_admissible(nm.pack_state(clear, top, np.zeros(3), on_rate), "x0")  # tilt on hi, |omega| on its bound
    with pytest.raises(ValueError, match=r"x0.angular_velocity_rad_s: \|omega\|"):
        mpc.check_admissible(nm.pack_state(clear, top, np.zeros(3), on_rate * 1.001), "x0")
    mpc.check_admissible(nm.pack_state(clear, top, np.zeros(3), on_rate * 1.5), "x0",
                         omega_max_rad_s=1.5 * c.omega_max_rad_s)
    with pytest.raises(ValueError, match="x0.rotation: tilt"):
        mpc.check_admissible(nm.pack_state(clear, top, np.zeros(3), np.zeros(3)), "x0", tilt_band=(lo, hi - 1e-3))

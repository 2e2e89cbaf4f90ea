"""Construction of the controllers of the core for a realised scenario (tube-MPC and baseline).

The simulator only needs ``step(load_state, vehicle_states, reference, t_s) -> ControlOutput``;
this module maps a scenario's obstacles and constraints onto each controller's constructor.
"""
from __future__ import annotations

from typing import Any

from mavts_plant.scenario import RealisedScenario


class ControllerUnavailable(RuntimeError):
    """The control core does not (yet) provide the requested controller."""


def build_controller(name: str, airframe: Any, realised: RealisedScenario) -> Any:
    """A fresh controller ``name`` (``tube_mpc`` or ``baseline``) for ``realised``.

    Raises
    ------
    ValueError
        Unknown name, or the controller rejects the scenario (e.g. an infeasible start).
    ControllerUnavailable
        The core module is missing.
    """
    if name == "baseline":
        try:
            from mavts_controller.baseline import BaselineController
        except ImportError as exc:
            raise ControllerUnavailable(f"baseline controller not available: {exc}") from exc
        return BaselineController(airframe_for_scenario(airframe, realised))
    if name == "tube_mpc":
        try:
            from mavts_controller.algorithm import TubeMpcController
            from mavts_controller.mpc.configure import mpc_config
            from mavts_controller.mpc.types import Obstacle
        except ImportError as exc:
            raise ControllerUnavailable(f"tube_mpc controller not available: {exc}") from exc
        obstacles = [Obstacle(centre_m=c.copy(), radius_m=float(r))
                     for c, r in zip(realised.obstacle_centres_m, realised.obstacle_radii_m)]
        scenario_airframe = airframe_for_scenario(airframe, realised)
        # Offline: judge the NMPC's time budget on CPU time, so a run's result does not
        # depend on the machine's load (a preempted solve is not an overrun).
        config = mpc_config(scenario_airframe, budget_clock="cpu")
        return TubeMpcController(scenario_airframe, obstacles=obstacles, mpc_config=config)
    raise ValueError(f"controller = {name!r} must be 'tube_mpc' or 'baseline'")


def airframe_for_scenario(airframe: Any, realised: RealisedScenario) -> Any:
    """The airframe with its state limits replaced by the scenario's constraints.

    The scenario file is where the tilt band (PAPER-NOTES 1), the joint range L_c and
    the rate bound of a study are stated; the controller must see the same numbers
    the monitors check (or, with ``constraints.controller_tilt_cos``, a band inside the
    monitored one). Same conversion as the HIL controller node's (its wrench set
    is chosen for the scenario's band too).
    """
    from mavts_controller.controller_setup import airframe_with_state_limits

    cons = realised.scenario.constraints
    return airframe_with_state_limits(airframe, cons.controlled_tilt_cos, cons.angular_rate_max_rad_s,
                                      cons.joint_cos_min)


def check_start_and_goal(controller: Any, realised: RealisedScenario) -> None:
    """Ask the controller whether the realised start and goal are admissible for it (ValueError if not).

    The tube-MPC checks them against its own (tightened) sets; the baseline has no
    such check and accepts anything the scenario loader accepted.
    """
    mpc = getattr(controller, "mpc", None)
    check = getattr(mpc, "check_admissible", None)
    if check is None:
        return
    import numpy as np
    from mavts_controller.state import LoadState

    zero = np.zeros(3)
    # The start is a measured state: the controller itself checks it against the
    # untightened band (Algorithm 1's initialisation), so the same is done here.
    cons = realised.scenario.constraints
    check(LoadState(realised.initial_position_m, realised.initial_rotation, zero, zero), "initial",
          tuple(cons.controlled_tilt_cos), cons.angular_rate_max_rad_s)
    check(LoadState(realised.goal_position_m, realised.goal_rotation, zero, zero), "goal")

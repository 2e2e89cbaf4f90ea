"""The plant in real time (ROS-free core of the plant node).

:func:`build_plant` assembles the plant of a run (airframe, scenario, timing,
seeded disturbances) the same way for the offline simulator and the node.
:class:`RealTimePlant` advances it against a wall clock in whole control
periods: it catches up when the caller was late, and when it is more than
``max_catch_up_periods`` behind it skips ahead and counts the overrun (the
simulated time then lags the wall clock by the skipped periods, which the
node reports).

Ground support (for take-off and landing in HIL runs; the paper's study flies
without ground): the system COM cannot go below ``ground_z_m`` ({E} is z
down, so "below" is z > ground_z_m). While the load rests there it is held
still (v = 0, omega = 0) until the vehicles' total lift
sum_i T_i e3'R_i e3 exceeds the weight m_t g; a descent that reaches the
ground stops there (an inelastic touchdown) and the load settles level on its
landing gear, keeping its yaw.
"""
from __future__ import annotations

import math

import numpy as np

from mavts_plant.disturbance import DisturbanceGenerator
from mavts_plant.plant import Plant, commands_to_vector
from mavts_plant.rigid_body import pack_rigid_body_numeric
from mavts_plant.scenario import RealisedScenario, Scenario
from mavts_plant.study.simulator import SimulationSettings, level_vehicle_rotation, reset_at_start, start_disturbances
from mavts_plant.study.simulator import build_plant as build_simulator_plant

E3 = np.array([0.0, 0.0, 1.0])


def build_plant(airframe, scenario: Scenario, settings: SimulationSettings
                ) -> tuple[Plant, DisturbanceGenerator, RealisedScenario]:
    """Plant, disturbance generator and realised scenario of one seeded run, reset at the start state.

    The same construction as the offline simulator's (one seed gives the same
    start and the same disturbance draws in both).
    """
    realised = scenario.realise(settings.seed)
    plant = build_simulator_plant(airframe, scenario, settings)
    reset_at_start(plant, realised)
    return plant, start_disturbances(scenario, plant.model.n, settings.seed), realised


class RealTimePlant:
    """A :class:`Plant` stepped against a clock, with the latest commands held.

    Parameters
    ----------
    plant, disturbance : from :func:`build_plant`.
    start_time_s : clock value [s] at which simulated time is 0.
    max_catch_up_periods : periods run in one call at most before skipping.
    ground_z_m : ground level of the system COM [m; {E}, z down]; None = no ground.
    """

    def __init__(self, plant: Plant, disturbance: DisturbanceGenerator, start_time_s: float,
                 max_catch_up_periods: int = 5, ground_z_m: float | None = None) -> None:
        if max_catch_up_periods < 1:
            raise ValueError(f"max_catch_up_periods = {max_catch_up_periods} must be >= 1")
        self.plant = plant
        self.disturbance = disturbance
        self.period_s = plant.config.control_period_s
        self.max_catch_up_periods = int(max_catch_up_periods)
        self.ground_z_m = ground_z_m
        self.grounded = ground_z_m is not None
        self.periods_done = 0
        self.periods_skipped = 0
        self.overruns = 0
        self._epoch_s = float(start_time_s)
        self._commands: np.ndarray | None = None
        self._weight_N = plant.model.rigid_body.m_t_kg * plant.model.rigid_body.gravity_m_s2
        self._ground_pose: tuple[np.ndarray, np.ndarray] | None = None
        if self.grounded:
            self._touch_down()

    @property
    def sim_time_s(self) -> float:
        return self.periods_done * self.period_s

    def set_commands(self, commands: list) -> None:
        """Latest per-vehicle VehicleCommand list (held until the next one)."""
        if len(commands) != self.plant.n:
            raise ValueError(f"commands has {len(commands)} entries, the plant has n = {self.plant.n} vehicles")
        self._commands = commands_to_vector(commands)

    def advance_to(self, now_s: float) -> int:
        """Run the control periods due by ``now_s``; returns how many ran."""
        due = int(math.floor((now_s - self._epoch_s) / self.period_s + 1e-9)) - self.periods_done - self.periods_skipped
        if due <= 0 or self._commands is None:
            if self._commands is None and due > 0:
                self.periods_skipped += due  # nothing to apply yet: time passes without a plant
            return 0
        if due > self.max_catch_up_periods:
            self.overruns += 1
            self.periods_skipped += due - self.max_catch_up_periods
            due = self.max_catch_up_periods
        for _ in range(due):
            self.plant.advance(self._commands, self.disturbance.at(self.sim_time_s))
            self.periods_done += 1
            self._apply_ground()
        return due

    # ----------------------------------------------------------------- ground
    def lift_N(self) -> float:
        """Total upward thrust sum_i T_i e3'R_i e3 [N] (z down: up is -e3)."""
        rotations = self.plant.vehicle_rotations()
        thrusts = self.plant.vehicle_thrusts_N()
        return float(sum(T * float(E3 @ R @ E3) for T, R in zip(thrusts, rotations)))

    def _apply_ground(self) -> None:
        if self.ground_z_m is None:
            return
        if self.grounded:
            if self.lift_N() > self._weight_N:
                self.grounded = False  # lift-off: the dynamics take over from here
            else:
                self._hold_on_ground()
        elif self.plant.position_m()[2] >= self.ground_z_m and self.plant.velocity_m_s()[2] >= 0.0:
            self._touch_down()

    def _touch_down(self) -> None:
        """Rest where the load meets the ground, settled level on its gear (yaw kept); then held."""
        self.grounded = True
        position = self.plant.position_m().copy()
        position[2] = self.ground_z_m
        self._ground_pose = (position, level_vehicle_rotation(self.plant.rotation()))
        self._hold_on_ground()

    def _hold_on_ground(self) -> None:
        assert self._ground_pose is not None
        position, rotation = self._ground_pose
        # The vehicles keep turning on their joints; only the load is held.
        rigid_body = pack_rigid_body_numeric(position, rotation, np.zeros(3), np.zeros(3),
                                             list(self.plant.vehicle_rotations()), list(self.plant.vehicle_rates()))
        self.plant.set_rigid_body_vector(rigid_body)


# Vehicle status bits; equal to the STATUS_* constants of mavts_msgs/VehicleTelemetry (a test checks).
STATUS_THRUST_SATURATED = 4
STATUS_JOINT_LIMIT = 8


def vehicle_status_flags(plant: Plant, joint_cos_min: float, max_thrust_N: float) -> list[int]:
    """Per vehicle: joint cone e3'R0'R_i e3 >= L_c violated, thrust at or above T_m."""
    R0 = plant.rotation()
    flags = []
    for R_i, thrust_N in zip(plant.vehicle_rotations(), plant.vehicle_thrusts_N()):
        flag = 0
        if float(E3 @ R0.T @ R_i @ E3) < joint_cos_min:
            flag |= STATUS_JOINT_LIMIT
        if thrust_N >= max_thrust_N:
            flag |= STATUS_THRUST_SATURATED
        flags.append(flag)
    return flags

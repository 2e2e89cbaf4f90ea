"""Build the tube-MPC controller of a run from plain settings (ROS-free).

A node or a worker process gets a :class:`ControllerSpec` (picklable: names
and numbers only) and builds the same :class:`TubeMpcController` from it.
The state limits of a mission (tilt band, rate bound, joint range) replace
the airframe's defaults, and the admissible wrench set is chosen for the same
tilt band (Lemma 1's member that contains the hover wrenches of the band,
see docs/model_and_sets.md), so the controller, the Decision node and the
plant's monitors all check the same numbers.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from mavts_controller.airframe import Airframe, load_airframe


@dataclass(frozen=True)
class ControllerSpec:
    """What a run's controller is built from.

    Attributes
    ----------
    airframe : airframe name or YAML path.
    tilt_cos_band : (a, b) of a <= e3'R0e3 <= b [-].
    angular_rate_max_rad_s : bound on ||omega0|| [rad/s].
    joint_cos_min : L_c of (14) [-].
    obstacles : ((x, y, z, radius), ...) spheres [m; {E}] (physical radii; the tube is added).
    """

    airframe: str = "prototype_3quad"
    tilt_cos_band: tuple[float, float] = (0.8, 0.85)
    angular_rate_max_rad_s: float = 1.0
    joint_cos_min: float = 0.7
    obstacles: tuple[tuple[float, float, float, float], ...] = ()

    def __post_init__(self) -> None:
        low, high = self.tilt_cos_band
        if not -1.0 <= low < high <= 1.0:
            raise ValueError(f"tilt_cos_band = {self.tilt_cos_band} must satisfy -1 <= a < b <= 1")
        if not 0.0 < self.joint_cos_min < 1.0:
            raise ValueError(f"joint_cos_min = {self.joint_cos_min} must be in (0, 1)")
        if not self.angular_rate_max_rad_s > 0.0:
            raise ValueError(f"angular_rate_max_rad_s = {self.angular_rate_max_rad_s} must be > 0")
        for index, obstacle in enumerate(self.obstacles):
            if len(obstacle) != 4 or not np.all(np.isfinite(obstacle)) or obstacle[3] <= 0.0:
                raise ValueError(f"obstacles[{index}] = {obstacle} must be finite (x, y, z, radius > 0) [m]")


def airframe_with_state_limits(airframe: Airframe, tilt_cos_band: tuple[float, float],
                               angular_rate_max_rad_s: float, joint_cos_min: float) -> Airframe:
    """The airframe with a mission's state limits, its wrench set chosen for the same band."""
    low, high = (float(v) for v in tilt_cos_band)
    limits = replace(airframe.limits, tilt_cos_min=low, tilt_cos_max=high, omega_max_rad_s=angular_rate_max_rad_s)
    wrench_set = replace(airframe.wrench_set, hover_tilt_cos_min=max(low, 1e-6), hover_tilt_cos_max=high)
    return replace(airframe, limits=limits, wrench_set=wrench_set, joint_cos_min=joint_cos_min)


def build_tube_mpc(spec: ControllerSpec):
    """The TubeMpcController of ``spec`` (ValueError when its sets or gains are inconsistent)."""
    from mavts_controller.algorithm import TubeMpcController
    from mavts_controller.mpc.types import Obstacle

    airframe = airframe_with_state_limits(load_airframe(spec.airframe), spec.tilt_cos_band,
                                          spec.angular_rate_max_rad_s, spec.joint_cos_min)
    obstacles = [Obstacle(centre_m=np.array(o[:3], dtype=float), radius_m=float(o[3])) for o in spec.obstacles]
    return TubeMpcController(airframe, obstacles=obstacles)

"""Scenario files (YAML): start, goal, obstacles, constraints, disturbances, randomisation.

A scenario is validated when loaded (every error names the field, the value and the
bound) and *realised* for a seed: the random start offset and yaw are drawn, the
``midpoint`` obstacle is placed halfway between the drawn start and the goal, and the
realised start and goal are checked against the admissible set (Remark 3).

Reading of the paper's R0(0) = exp(z4^) exp(0.4 (1,1,0)^): z4 is a random *yaw* about
e3, z4 = psi e3 with psi ~ U[-yaw_rad, yaw_rad) (PAPER-NOTES 5), so the tilt
e3^T R0 e3 = cos(0.566 rad) = 0.844 stays in the band; a random unit axis would not.
"""
from __future__ import annotations

import importlib.resources
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from mavts_controller.config_keys import check_schema

from mavts_plant.disturbance import DEFAULT_REDRAW_PERIOD_S, DisturbanceBounds


def _packaged_scenario_names() -> tuple[str, ...]:
    """Names of the YAML files shipped in ``mavts_plant/scenarios`` (``paper`` first)."""
    files = importlib.resources.files("mavts_plant").joinpath("scenarios").iterdir()
    names = sorted(f.name[:-len(".yaml")] for f in files if f.name.endswith(".yaml"))
    return tuple(sorted(names, key=lambda n: n != "paper"))


SCENARIO_NAMES = _packaged_scenario_names()
REQUIRED_KEYS = ("name", "duration_s", "initial", "goal", "obstacles", "constraints", "disturbance", "randomize")
MIDPOINT = "midpoint"
# Goal tolerances c1, c2 of Problem 1 (ours: at most 0.15 m and 0.1 rad).
DEFAULT_POSITION_TOLERANCE_M = 0.15
DEFAULT_ATTITUDE_TOLERANCE_RAD = 0.1
# Window over which the final errors are taken (max over the last 2 s).
DEFAULT_SETTLE_WINDOW_S = 2.0
E3 = np.array([0.0, 0.0, 1.0])
_POSE = {"position_m": None, "rotation_vector_rad": None}
SCENARIO_SCHEMA = {
    "name": None, "duration_s": None, "initial": _POSE, "goal": _POSE,
    "obstacles": [{"center_m": None, "radius_m": None}],
    "constraints": {"load_tilt_cos": None, "controller_tilt_cos": None, "joint_cos_min": None,
                    "angular_rate_max_rad_s": None},
    "disturbance": {"vehicle_rad_s2": None, "load_m_s2": None, "load_rad_s2": None, "vehicle_m_s2": None,
                    "redraw_period_s": None},
    "randomize": {"position_m": None, "yaw_rad": None},
    "tolerances": {"position_m": None, "attitude_rad": None, "settle_window_s": None},
}
"""Every key a scenario file may have, level by level (config_keys.check_schema refuses any other)."""


def _exp_so3(rotvec: np.ndarray) -> np.ndarray:
    from mavts_controller.so3 import exp_so3
    return exp_so3(rotvec)


def _vec3(value: Any, field: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{field} = {value!r} must be a list of 3 numbers") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{field} = {value!r} must be a list of 3 finite numbers")
    return arr


def _number(value: Any, field: str, lo: float | None = None, hi: float | None = None,
            lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{field} = {value!r} must be a number")
    x = float(value)
    if not np.isfinite(x):
        raise ValueError(f"{field} = {value!r} must be finite")
    if lo is not None and (x <= lo if lo_open else x < lo):
        raise ValueError(f"{field} = {x} must be {'>' if lo_open else '>='} {lo}")
    if hi is not None and x > hi:
        raise ValueError(f"{field} = {x} must be <= {hi}")
    return x


def _mapping(data: Any, field: str) -> Mapping[str, Any]:
    if not isinstance(data, Mapping):
        raise ValueError(f"{field} must be a mapping, got {type(data).__name__}")
    return data


@dataclass(frozen=True)
class Obstacle:
    """Sphere to keep the system COM out of: centre [m; {E}] (or ``midpoint``) and radius [m]."""

    center_m: np.ndarray | str
    radius_m: float


@dataclass(frozen=True)
class ScenarioConstraints:
    """State constraints: tilt band lo <= e3^T R0 e3 <= hi, joint cos >= L_c, ||omega0|| <= max.

    ``controller_tilt_cos`` is the band the controller is built for (its state band, and the
    hover band its wrench set must hold), inside ``load_tilt_cos``, which the monitors check;
    ``None``: the same band. A narrower one is for a band whose edge the vehicles cannot hold
    the load at (``paper_fig7``: docs/scenarios.md).
    """

    load_tilt_cos: tuple[float, float]
    joint_cos_min: float
    angular_rate_max_rad_s: float
    controller_tilt_cos: tuple[float, float] | None = None

    @property
    def controlled_tilt_cos(self) -> tuple[float, float]:
        """The band the controller is built for (``controller_tilt_cos`` or ``load_tilt_cos``)."""
        return self.load_tilt_cos if self.controller_tilt_cos is None else self.controller_tilt_cos


@dataclass(frozen=True)
class Scenario:
    """A validated scenario file (see module docstring and docs/scenarios.md)."""

    name: str
    duration_s: float
    initial_position_m: np.ndarray
    initial_rotation_vector_rad: np.ndarray
    goal_position_m: np.ndarray
    goal_rotation_vector_rad: np.ndarray
    obstacles: tuple[Obstacle, ...]
    constraints: ScenarioConstraints
    disturbance: DisturbanceBounds
    randomize_position_m: np.ndarray
    randomize_yaw_rad: float
    position_tolerance_m: float = DEFAULT_POSITION_TOLERANCE_M
    attitude_tolerance_rad: float = DEFAULT_ATTITUDE_TOLERANCE_RAD
    settle_window_s: float = DEFAULT_SETTLE_WINDOW_S
    source: str = "<dict>"

    def realise(self, seed: int) -> "RealisedScenario":
        """Draw the random start for ``seed`` and check it (ValueError when not admissible)."""
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5CE7]))
        offset = rng.uniform(0.0, 1.0, 3) * self.randomize_position_m
        yaw = rng.uniform(-1.0, 1.0) * self.randomize_yaw_rad
        p0 = self.initial_position_m + offset
        R0 = _exp_so3(yaw * E3) @ _exp_so3(self.initial_rotation_vector_rad)
        Rg = _exp_so3(self.goal_rotation_vector_rad)
        centres, radii = [], []
        for ob in self.obstacles:
            c = 0.5 * (p0 + self.goal_position_m) if isinstance(ob.center_m, str) else ob.center_m
            centres.append(np.asarray(c, float))
            radii.append(ob.radius_m)
        realised = RealisedScenario(scenario=self, seed=int(seed), initial_position_m=p0, initial_rotation=R0,
                                    initial_yaw_rad=yaw, goal_position_m=self.goal_position_m.copy(),
                                    goal_rotation=Rg, obstacle_centres_m=np.array(centres).reshape(-1, 3),
                                    obstacle_radii_m=np.array(radii, dtype=float))
        realised.check_admissible()
        return realised


@dataclass(frozen=True)
class RealisedScenario:
    """A scenario with its random draws made: concrete start, goal and obstacle centres."""

    scenario: Scenario
    seed: int
    initial_position_m: np.ndarray
    initial_rotation: np.ndarray
    initial_yaw_rad: float
    goal_position_m: np.ndarray
    goal_rotation: np.ndarray
    obstacle_centres_m: np.ndarray  # (k, 3) [m; {E}]
    obstacle_radii_m: np.ndarray  # (k,) [m]

    def check_admissible(self) -> None:
        """Start and goal must lie in the admissible set: outside every obstacle and inside the tilt band."""
        lo, hi = self.scenario.constraints.load_tilt_cos
        for label, p, R in (("initial", self.initial_position_m, self.initial_rotation),
                            ("goal", self.goal_position_m, self.goal_rotation)):
            tilt = float(E3 @ R @ E3)
            if not lo - 1e-9 <= tilt <= hi + 1e-9:
                raise ValueError(f"{label}.rotation_vector_rad gives e3^T R0 e3 = {tilt:.4f}, outside "
                                 f"constraints.load_tilt_cos = [{lo}, {hi}] (not admissible, Remark 3)")
            for k, (c, r) in enumerate(zip(self.obstacle_centres_m, self.obstacle_radii_m)):
                dist = float(np.linalg.norm(p - c))
                if dist <= r:
                    raise ValueError(f"{label}.position_m = {p.round(4).tolist()} is inside obstacles[{k}] "
                                     f"(distance {dist:.4f} m <= radius_m {r} m)")


def scenario_from_dict(data: Any, source: str = "<dict>") -> Scenario:
    """Validate a parsed scenario mapping; ValueError names the first bad field."""
    data = _mapping(data, f"{source}: top level")
    check_schema(data, SCENARIO_SCHEMA, f"scenario {source}")
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise ValueError(f"{source}: missing keys {missing} (required: {list(REQUIRED_KEYS)})")
    name = data["name"]
    if not isinstance(name, str) or not name:
        raise ValueError(f"name = {name!r} must be a non-empty string")
    duration = _number(data["duration_s"], "duration_s", lo=0.0, lo_open=True)
    initial = _mapping(data["initial"], "initial")
    goal = _mapping(data["goal"], "goal")
    obstacles_raw = data["obstacles"] if data["obstacles"] is not None else []
    if not isinstance(obstacles_raw, list):
        raise ValueError(f"obstacles must be a list, got {type(obstacles_raw).__name__}")
    obstacles = []
    for k, ob in enumerate(obstacles_raw):
        ob = _mapping(ob, f"obstacles[{k}]")
        centre = ob.get("center_m")
        if centre != MIDPOINT:
            centre = _vec3(centre, f"obstacles[{k}].center_m")
        radius = _number(ob.get("radius_m"), f"obstacles[{k}].radius_m", lo=0.0, lo_open=True)
        obstacles.append(Obstacle(center_m=centre, radius_m=radius))
    cons = _mapping(data["constraints"], "constraints")
    band = cons.get("load_tilt_cos")
    if not isinstance(band, (list, tuple)) or len(band) != 2:
        raise ValueError(f"constraints.load_tilt_cos = {band!r} must be [lo, hi]")
    lo = _number(band[0], "constraints.load_tilt_cos[0]", lo=0.0, hi=1.0)
    hi = _number(band[1], "constraints.load_tilt_cos[1]", lo=0.0, hi=1.0)
    if lo > hi:
        raise ValueError(f"constraints.load_tilt_cos = [{lo}, {hi}]: lo must be <= hi")
    controller_band = None
    if cons.get("controller_tilt_cos") is not None:
        band = cons["controller_tilt_cos"]
        if not isinstance(band, (list, tuple)) or len(band) != 2:
            raise ValueError(f"constraints.controller_tilt_cos = {band!r} must be [lo, hi]")
        c_lo = _number(band[0], "constraints.controller_tilt_cos[0]", lo=lo, hi=hi)
        c_hi = _number(band[1], "constraints.controller_tilt_cos[1]", lo=c_lo, hi=hi)
        controller_band = (c_lo, c_hi)
    constraints = ScenarioConstraints(
        load_tilt_cos=(lo, hi), controller_tilt_cos=controller_band,
        joint_cos_min=_number(cons.get("joint_cos_min"), "constraints.joint_cos_min", lo=0.0, hi=1.0, lo_open=True),
        angular_rate_max_rad_s=_number(cons.get("angular_rate_max_rad_s"), "constraints.angular_rate_max_rad_s",
                                       lo=0.0, lo_open=True))
    dist = _mapping(data["disturbance"], "disturbance")
    bounds = DisturbanceBounds(
        vehicle_rad_s2=_number(dist.get("vehicle_rad_s2"), "disturbance.vehicle_rad_s2", lo=0.0),
        load_m_s2=_number(dist.get("load_m_s2"), "disturbance.load_m_s2", lo=0.0),
        load_rad_s2=_number(dist.get("load_rad_s2"), "disturbance.load_rad_s2", lo=0.0),
        vehicle_m_s2=_number(dist.get("vehicle_m_s2", 0.0), "disturbance.vehicle_m_s2", lo=0.0),
        redraw_period_s=_number(dist.get("redraw_period_s", DEFAULT_REDRAW_PERIOD_S), "disturbance.redraw_period_s",
                                lo=0.0, lo_open=True))
    rnd = _mapping(data["randomize"], "randomize")
    rnd_pos = _vec3(rnd.get("position_m", [0.0, 0.0, 0.0]), "randomize.position_m")
    if np.any(rnd_pos < 0.0):
        raise ValueError(f"randomize.position_m = {rnd_pos.tolist()} must be >= 0 per axis")
    tol = _mapping(data.get("tolerances", {}), "tolerances")
    scenario = Scenario(
        name=name, duration_s=duration,
        initial_position_m=_vec3(initial.get("position_m"), "initial.position_m"),
        initial_rotation_vector_rad=_vec3(initial.get("rotation_vector_rad"), "initial.rotation_vector_rad"),
        goal_position_m=_vec3(goal.get("position_m"), "goal.position_m"),
        goal_rotation_vector_rad=_vec3(goal.get("rotation_vector_rad"), "goal.rotation_vector_rad"),
        obstacles=tuple(obstacles), constraints=constraints, disturbance=bounds,
        randomize_position_m=rnd_pos,
        randomize_yaw_rad=_number(rnd.get("yaw_rad", 0.0), "randomize.yaw_rad", lo=0.0, hi=np.pi + 1e-6),
        position_tolerance_m=_number(tol.get("position_m", DEFAULT_POSITION_TOLERANCE_M), "tolerances.position_m",
                                     lo=0.0, hi=DEFAULT_POSITION_TOLERANCE_M, lo_open=True),
        attitude_tolerance_rad=_number(tol.get("attitude_rad", DEFAULT_ATTITUDE_TOLERANCE_RAD),
                                       "tolerances.attitude_rad", lo=0.0, hi=DEFAULT_ATTITUDE_TOLERANCE_RAD,
                                       lo_open=True),
        settle_window_s=_number(tol.get("settle_window_s", DEFAULT_SETTLE_WINDOW_S), "tolerances.settle_window_s",
                                lo=0.0, lo_open=True),
        source=source)
    if scenario.settle_window_s > duration:
        raise ValueError(f"tolerances.settle_window_s = {scenario.settle_window_s} must be <= duration_s = {duration}")
    # The un-randomised start and the goal must already be admissible (the draws are re-checked in realise()).
    _check_nominal(scenario)
    return scenario


def _check_nominal(scenario: Scenario) -> None:
    """Admissibility of the goal and of the start without the random offset and yaw."""
    nominal = Scenario(**{**scenario.__dict__, "randomize_position_m": np.zeros(3), "randomize_yaw_rad": 0.0})
    nominal.realise(0)


def load_scenario(name_or_path: str) -> Scenario:
    """Load a packaged scenario (``paper``, ``hover``, ``short``) or a YAML file path."""
    if name_or_path in SCENARIO_NAMES:
        text = importlib.resources.files("mavts_plant").joinpath("scenarios", f"{name_or_path}.yaml").read_text()
        source = name_or_path
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise ValueError(f"scenario {name_or_path!r} is neither one of {list(SCENARIO_NAMES)} nor a file")
        text, source = path.read_text(), str(path)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"scenario {source}: malformed YAML: {exc}") from None
    return scenario_from_dict(data, source)

"""Airframe configuration (YAML) and the system model of the paper, (8), (13).

Sections of ``airframes/<name>.yaml``
-------------------------------------
* ``vehicle``, ``vehicle_positions_m``, ``load``, ``joint_cos_min``,
  ``gravity_m_s2``, ``limits``, ``wrench_set``, ``tightening``, ``gains``, ``attitude_gains``,
  ``disturbance_bounds``: the model, read by this module, ``wrench_set``,
  ``tube``, ``feedback``, ``terminal`` and ``attitude_control``.
* ``mpc`` (``horizon_s``, ``sample_s``, ``weights``: any float keys,
  ``options``: any scalar keys): the NMPC's settings (``mpc.configure``). This
  module only checks that horizon/sample are positive and weights finite.

Units are SI and stated in every key name; frames follow the paper
(world {E} z down, load frame {F_l} at the load COM, {F_c} parallel at the
system COM).
"""
from __future__ import annotations

import importlib.resources
import math
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

from mavts_controller.config_keys import check_known_keys
from mavts_controller.so3 import hat
from mavts_controller.state import frozen_array

FloatArray = NDArray[np.float64]

AIRFRAME_NAMES = ("paper_6quad", "prototype_3quad")
# Vehicles count as collinear (load not 6-DOF actuated, paper sec. 2.1) when the
# second singular value of the centred positions is below this [m].
COLLINEAR_TOLERANCE_M = 1e-3


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be finite and > 0, got {value}")
    return v


def _check_inertia(name: str, J: FloatArray) -> None:
    if np.max(np.abs(J - J.T)) > 1e-12 * max(1.0, float(np.max(np.abs(J)))):
        raise ValueError(f"{name} must be symmetric, got {J.tolist()}")
    eig = np.linalg.eigvalsh(J)
    if eig[0] <= 0.0:
        raise ValueError(f"{name} must be positive definite, smallest eigenvalue {eig[0]:.6g} (bound > 0)")
    # Triangle inequality of principal moments (a physical body).
    if eig[2] > eig[0] + eig[1] + 1e-12:
        raise ValueError(f"{name} violates the triangle inequality of principal moments: {eig.tolist()}")


@dataclass(frozen=True)
class VehicleParams:
    """One quadrotor (paper Table 2). Thrust along -R_i e3, torque in {O_i}."""

    mass_kg: float
    inertia_kg_m2: FloatArray
    max_thrust_N: float  # T_m (Assumption 1) = thrust_weight_ratio * m_i * g
    thrust_weight_ratio: float  # paper's L2 = 3 in "L2 m_i g"
    rotor_thrust_coeff_N_s2_rad2: float  # thrust = k_f * w^2
    rotor_drag_coeff_Nm_s2_rad2: float  # drag torque = k_m * w^2
    arm_length_m: float  # rotor distance from the vehicle COM (not in the paper)
    actuator_time_constant_s: float  # T_a of G(s) = e^{-tau_a s}/(1 + T_a s), sec. 5.1.1
    actuator_delay_s: float  # tau_a

    def __post_init__(self) -> None:
        _positive("vehicle.mass_kg", self.mass_kg)
        object.__setattr__(self, "inertia_kg_m2", frozen_array(self.inertia_kg_m2, (3, 3), "vehicle.inertia_kg_m2"))
        _check_inertia("vehicle.inertia_kg_m2", self.inertia_kg_m2)
        _positive("vehicle.max_thrust_N", self.max_thrust_N)
        if self.thrust_weight_ratio <= 1.0:
            raise ValueError(f"vehicle.thrust_weight_ratio must be > 1, got {self.thrust_weight_ratio}")
        _positive("vehicle.rotor_thrust_coeff_N_s2_rad2", self.rotor_thrust_coeff_N_s2_rad2)
        _positive("vehicle.rotor_drag_coeff_Nm_s2_rad2", self.rotor_drag_coeff_Nm_s2_rad2)
        _positive("vehicle.arm_length_m", self.arm_length_m)
        _positive("vehicle.actuator_time_constant_s", self.actuator_time_constant_s)
        if not (math.isfinite(self.actuator_delay_s) and self.actuator_delay_s >= 0.0):
            raise ValueError(f"vehicle.actuator_delay_s must be >= 0, got {self.actuator_delay_s}")

    @property
    def max_rotor_speed_rad_s(self) -> float:
        """Rotor speed giving T_m / 4 per rotor [rad/s]."""
        return math.sqrt(self.max_thrust_N / (4.0 * self.rotor_thrust_coeff_N_s2_rad2))


@dataclass(frozen=True)
class LoadParams:
    """The carried load: a homogeneous box with its COM at the {F_l} origin.

    Notes
    -----
    Inertia of a box ``a x b x c`` [m] of mass m about its centre:
    ``diag(b^2 + c^2, a^2 + c^2, a^2 + b^2) m / 12`` (not in the paper).
    """

    mass_kg: float
    shape: str
    dimensions_m: FloatArray  # (a, b, c) along the {F_l} x, y, z axes

    def __post_init__(self) -> None:
        _positive("load.mass_kg", self.mass_kg)
        if self.shape != "box":
            raise ValueError(f"load.shape must be 'box', got {self.shape!r}")
        dims = frozen_array(self.dimensions_m, (3,), "load.dimensions_m")
        for k, d in zip("abc", dims):
            _positive(f"load.dimensions_m[{k}]", d)
        object.__setattr__(self, "dimensions_m", dims)

    @property
    def inertia_kg_m2(self) -> FloatArray:
        """M0 [kg m^2; {F_l}] of the box about its COM."""
        a, b, c = self.dimensions_m
        return np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) * (self.mass_kg / 12.0)


@dataclass(frozen=True)
class Limits:
    """State limits of the scenario (paper 5.1.1)."""

    tilt_cos_min: float  # a in a <= e3^T R0 e3 (paper 0.8; Fig. 7 caption 0.7)
    tilt_cos_max: float  # b (paper 0.85)
    omega_max_rad_s: float  # ||omega0|| bound (paper 1 rad/s)

    def __post_init__(self) -> None:
        if not (-1.0 <= self.tilt_cos_min < self.tilt_cos_max <= 1.0):
            raise ValueError(
                f"limits need -1 <= tilt_cos_min < tilt_cos_max <= 1, got {self.tilt_cos_min}, {self.tilt_cos_max}"
            )
        _positive("limits.omega_max_rad_s", self.omega_max_rad_s)


@dataclass(frozen=True)
class WrenchSetDesign:
    """Inputs that pick one member of Lemma 1's family of U_w (see wrench_set.py)."""

    hover_tilt_cos_min: float  # hover wrenches to contain: e3^T R0 e3 in [min, max]
    hover_tilt_cos_max: float
    force_margin_N: float  # extra radius around every hover force (room for Delta_F)
    centre: str  # "hover_band" (our choice) or "gravity" (paper: |F_z + m_t g| <= F_m,z)

    def __post_init__(self) -> None:
        if not (0.0 < self.hover_tilt_cos_min <= self.hover_tilt_cos_max <= 1.0):
            raise ValueError(
                "wrench_set needs 0 < hover_tilt_cos_min <= hover_tilt_cos_max <= 1, got "
                f"{self.hover_tilt_cos_min}, {self.hover_tilt_cos_max}"
            )
        if not (math.isfinite(self.force_margin_N) and self.force_margin_N >= 0.0):
            raise ValueError(f"wrench_set.force_margin_N must be >= 0, got {self.force_margin_N}")
        if self.centre not in ("hover_band", "gravity"):
            raise ValueError(f"wrench_set.centre must be 'hover_band' or 'gravity', got {self.centre!r}")


@dataclass(frozen=True)
class TighteningPolicy:
    """How far the NMPC's sets (43)-(44) are shrunk when the full tube does not fit.

    With the paper's disturbance bounds the tube's Delta_F / Delta_tau exceed the
    room that U_w leaves around the band hover (PAPER-NOTES 2, 3), so the
    input tightening is capped; ``tube.tightened_sets`` reports whether it is
    complete. See docs/model_and_sets.md, "Tightened sets".
    """

    force_cap_N: float  # at most this much is taken off F_m_h and F_m_z
    torque_cap_fraction: float  # at most this fraction of tau_m is taken off
    tilt_margin_fraction: float  # tilt band shrink (fraction of its half-width) when the literal one is empty

    def __post_init__(self) -> None:
        if not (math.isfinite(self.force_cap_N) and self.force_cap_N >= 0.0):
            raise ValueError(f"tightening.force_cap_N must be >= 0, got {self.force_cap_N}")
        for name in ("torque_cap_fraction", "tilt_margin_fraction"):
            v = getattr(self, name)
            if not (0.0 <= v < 1.0):
                raise ValueError(f"tightening.{name} must be in [0, 1), got {v}")


@dataclass(frozen=True)
class Gains:
    """Load feedback (32)-(34), terminal laws (47)-(52) and the weights of V_r, V_t, N_r, N_t."""

    k1: float  # attitude -> reference rate (32) [1/s]
    k2: float  # rate feedback (33) [N m s]
    k3: float  # position feedback (34) [N/m]
    k4: float  # velocity feedback (34) [N s/m]
    k6: float  # terminal attitude (47) [1/s]
    k7: float  # terminal rate (48) [1/s]
    k8: float  # terminal position (51) [1/s]
    k9: float  # terminal velocity (52) [1/s]
    h11: float  # V_r weight (Prop. 3)
    h21: float  # V_t weights (Prop. 4)
    h22: float
    q11: float  # stage weights N_r, N_t
    q12: float
    q21: float
    q22: float
    r1: float
    r2: float

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            _positive(f"gains.{name}", getattr(self, name))


@dataclass(frozen=True)
class AttitudeGains:
    """Inner-loop gains (22)-(26), same for every vehicle."""

    k_i1: float  # (22)/(23) [1/s]
    k_i2: float  # (24)/(25) [1/s]
    eps: float  # tanh width in (25) [rad/s]
    eps1: float  # tanh width in (26) [rad/s]; the proof (A.2)-(A.5) needs eps1 == eps
    kappa1: float  # adaptation (26)
    gamma1: float  # sigma-modification (26) [1/s]

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            _positive(f"attitude_gains.{name}", getattr(self, name))


@dataclass(frozen=True)
class DisturbanceBounds:
    """Bounds (9), (12) and Lemma 3's attitude-tracking bound (PAPER-NOTES 8)."""

    b_0t_m_s2: float  # ||d_0,t|| [m/s^2]; sqrt(3) for U(-1, 1) per component
    b_0r_rad_s2: float  # ||d_0,r|| [rad/s^2]
    b_a_rad_s2: float  # ||d_i,r|| [rad/s^2] on each vehicle
    attitude_tracking_delta_R: float  # Delta_R >= ||(R_i - R_bar_i) e3|| (Lemma 3), dimensionless

    def __post_init__(self) -> None:
        for name in ("b_0t_m_s2", "b_0r_rad_s2", "b_a_rad_s2"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"disturbance_bounds.{name} must be >= 0, got {v}")
        if not (0.0 <= self.attitude_tracking_delta_R < 2.0):
            raise ValueError(
                f"disturbance_bounds.attitude_tracking_delta_R must be in [0, 2), got {self.attitude_tracking_delta_R}"
            )


@dataclass(frozen=True)
class MpcSettings:
    """NMPC settings (42): horizon, sample time, weights and solver options (``mpc.configure`` reads them)."""

    horizon_s: float
    sample_s: float
    weights: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))
    options: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))

    def __post_init__(self) -> None:
        _positive("mpc.horizon_s", self.horizon_s)
        _positive("mpc.sample_s", self.sample_s)
        if self.horizon_s < self.sample_s:
            raise ValueError(f"mpc.horizon_s ({self.horizon_s}) must be >= mpc.sample_s ({self.sample_s})")
        w = {}
        for k, v in dict(self.weights).items():
            fv = float(v)
            if not (math.isfinite(fv) and fv >= 0.0):
                raise ValueError(f"mpc.weights.{k} must be finite and >= 0, got {v}")
            w[str(k)] = fv
        object.__setattr__(self, "weights", MappingProxyType(w))
        object.__setattr__(self, "options", MappingProxyType(dict(self.options)))

    @property
    def horizon_steps(self) -> int:
        """N = round(horizon / sample)."""
        return int(round(self.horizon_s / self.sample_s))


@dataclass(frozen=True)
class Airframe:
    """A complete configuration: geometry, masses, limits, gains, bounds."""

    name: str
    vehicle_positions_m: FloatArray  # (n, 3) w_i [m; {F_l}]
    vehicle: VehicleParams
    load: LoadParams
    joint_cos_min: float  # L_c of (14)
    limits: Limits
    wrench_set: WrenchSetDesign
    tightening: TighteningPolicy
    gains: Gains
    attitude_gains: AttitudeGains
    disturbance_bounds: DisturbanceBounds
    mpc: MpcSettings
    gravity_m_s2: float = 9.81

    def __post_init__(self) -> None:
        w = np.array(self.vehicle_positions_m, dtype=float)
        if w.ndim != 2 or w.shape[1] != 3 or w.shape[0] < 3:
            raise ValueError(f"vehicle_positions_m must have shape (n, 3) with n >= 3, got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise ValueError("vehicle_positions_m must be finite")
        sv = np.linalg.svd(w - w.mean(axis=0), compute_uv=False)
        if sv[1] < COLLINEAR_TOLERANCE_M:
            raise ValueError(
                f"vehicle_positions_m are collinear: second singular value {sv[1]:.3g} m "
                f"(bound >= {COLLINEAR_TOLERANCE_M} m); the load is then not fully actuated"
            )
        w.setflags(write=False)
        object.__setattr__(self, "vehicle_positions_m", w)
        if not (0.0 < self.joint_cos_min < 1.0):
            raise ValueError(f"joint_cos_min (L_c) must be in (0, 1), got {self.joint_cos_min}")
        _positive("gravity_m_s2", self.gravity_m_s2)

    @property
    def n(self) -> int:
        """Number of vehicles."""
        return int(self.vehicle_positions_m.shape[0])


TOP_LEVEL_KEYS = ("name", "gravity_m_s2", "vehicle", "vehicle_positions_m", "load", "joint_cos_min", "limits",
                  "wrench_set", "tightening", "gains", "attitude_gains", "disturbance_bounds", "mpc")
"""The keys an airframe file may have at its top level (each section is checked against its dataclass)."""


def _section(data: Mapping[str, Any], key: str, source: str) -> Mapping[str, Any]:
    if key not in data or not isinstance(data[key], Mapping):
        raise ValueError(f"{source}: missing section '{key}'")
    return data[key]


def _build(cls: type, data: Mapping[str, Any], source: str, section: str, **extra: Any) -> Any:
    names = set(cls.__dataclass_fields__)
    check_known_keys(data, names | set(extra), source, section)
    prefix = f"{source}: {section}"
    kwargs = {k: data[k] for k in names if k in data}
    kwargs.update(extra)
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ValueError(f"{prefix}: {exc}") from exc


def airframe_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Airframe:
    """Build and validate an :class:`Airframe` from a parsed YAML mapping.

    Raises
    ------
    ValueError
        Missing section, unknown key or a value out of its bound (named).
    """
    check_known_keys(data, TOP_LEVEL_KEYS, source)
    g = float(data.get("gravity_m_s2", 9.81))
    veh = dict(_section(data, "vehicle", source))
    diag = veh.pop("inertia_diag_kg_m2", None)
    if diag is not None:
        veh["inertia_kg_m2"] = np.diag(np.asarray(diag, dtype=float))
    ratio = float(veh.get("thrust_weight_ratio", 0.0))
    mass = _positive("vehicle.mass_kg", veh.get("mass_kg", 0.0))
    veh.setdefault("max_thrust_N", ratio * mass * g)
    vehicle = _build(VehicleParams, veh, source, "vehicle")
    load = _build(LoadParams, _section(data, "load", source), source, "load")
    mpc_data = dict(_section(data, "mpc", source))
    return Airframe(
        name=str(data.get("name", source)),
        vehicle_positions_m=np.asarray(data.get("vehicle_positions_m"), dtype=float),
        vehicle=vehicle,
        load=load,
        joint_cos_min=float(data.get("joint_cos_min", float("nan"))),
        limits=_build(Limits, _section(data, "limits", source), source, "limits"),
        wrench_set=_build(WrenchSetDesign, _section(data, "wrench_set", source), source, "wrench_set"),
        tightening=_build(TighteningPolicy, _section(data, "tightening", source), source, "tightening"),
        gains=_build(Gains, _section(data, "gains", source), source, "gains"),
        attitude_gains=_build(AttitudeGains, _section(data, "attitude_gains", source), source, "attitude_gains"),
        disturbance_bounds=_build(
            DisturbanceBounds, _section(data, "disturbance_bounds", source), source, "disturbance_bounds"
        ),
        mpc=_build(MpcSettings, mpc_data, source, "mpc"),
        gravity_m_s2=g,
    )


def load_airframe(name_or_path: str) -> Airframe:
    """Load ``paper_6quad`` / ``prototype_3quad`` (package data) or a YAML file path."""
    import yaml  # local: only needed when reading files

    if name_or_path in AIRFRAME_NAMES:
        text = importlib.resources.files(__package__).joinpath("airframes", f"{name_or_path}.yaml").read_text()
        source = name_or_path
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise ValueError(f"airframe {name_or_path!r} is neither one of {AIRFRAME_NAMES} nor a file")
        text = path.read_text()
        source = str(path)
    data = yaml.safe_load(text)
    if not isinstance(data, Mapping):
        raise ValueError(f"{source}: top level must be a mapping")
    return airframe_from_dict(data, source)


@dataclass(frozen=True)
class SystemModel:
    """Rigid-body model of the whole system, paper (6)-(8), (13).

    Attributes
    ----------
    n : number of vehicles.
    m_t_kg : total mass m_t = m0 + sum m_i (8) [kg].
    M_t_kg_m2 : (3, 3) M_t of (8) [kg m^2; {F_c}].
    M_t_inv : (3, 3) inverse of M_t [1/(kg m^2)].
    w_c_m : (3,) system COM in {F_l} [m].
    vehicle_positions_m : (n, 3) w_i in {F_l} [m].
    l_m : (n, 3) l_i = w_i - w_c in {F_c} [m].
    B : (6, 3n) allocation matrix (13): u0 = B [Y_1; ...; Y_n].
    gravity_m_s2 : g [m/s^2], along +e3 of {E}.
    """

    n: int
    m_t_kg: float
    M_t_kg_m2: FloatArray
    M_t_inv: FloatArray
    w_c_m: FloatArray
    vehicle_positions_m: FloatArray
    l_m: FloatArray
    B: FloatArray
    gravity_m_s2: float

    @property
    def weight_N(self) -> float:
        """m_t g [N]."""
        return self.m_t_kg * self.gravity_m_s2


def build_system_model(airframe: Airframe) -> SystemModel:
    """Derive m_t, M_t (8), w_c, l_i and B (13) from an airframe.

    Notes
    -----
    ``M_t = M0 - sum_i m_i hat(w_i) (hat(w_i) - hat(w_c))``, (8): with the load
    COM at the {F_l} origin this equals the parallel-axis inertia of the load
    plus point masses m_i at w_i about the system COM (the vehicles' own
    inertia is excluded: they turn freely on their joints).
    """
    w = np.array(airframe.vehicle_positions_m)
    m_i = airframe.vehicle.mass_kg
    m_t = airframe.load.mass_kg + airframe.n * m_i
    w_c = (m_i * w.sum(axis=0)) / m_t
    Wc = hat(w_c)
    M_t = airframe.load.inertia_kg_m2.copy()
    for wi in w:
        Wi = hat(wi)
        M_t -= m_i * Wi @ (Wi - Wc)
    M_t = 0.5 * (M_t + M_t.T)
    l = w - w_c
    B = np.zeros((6, 3 * airframe.n))
    for i, li in enumerate(l):
        B[0:3, 3 * i : 3 * i + 3] = np.eye(3)
        B[3:6, 3 * i : 3 * i + 3] = hat(li)
    arrays = {"M_t": M_t, "M_t_inv": np.linalg.inv(M_t), "w_c": w_c, "w": w, "l": l, "B": B}
    for a in arrays.values():
        a.setflags(write=False)
    return SystemModel(
        n=airframe.n,
        m_t_kg=float(m_t),
        M_t_kg_m2=arrays["M_t"],
        M_t_inv=arrays["M_t_inv"],
        w_c_m=arrays["w_c"],
        vehicle_positions_m=arrays["w"],
        l_m=arrays["l"],
        B=arrays["B"],
        gravity_m_s2=airframe.gravity_m_s2,
    )

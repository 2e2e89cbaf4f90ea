"""State and command types shared by the controller, the plant and the nodes.

Frames (paper section 2): world {E} with z DOWN and gravity +e3; load frame
{F_l} at the load COM; system COM frame {F_c} parallel to {F_l}; vehicle body
frames {O_i}. Every array is stored as a read-only float64 copy, so a state
can be shared between components without one of them mutating it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

# Orthonormality tolerance max|R^T R - I| for rotations handed between
# components; loose enough for an integrator's drift between re-projections.
ROTATION_TOLERANCE = 1e-3

LOAD_REFERENCE_MODES = ("idle", "take_off", "flight", "hold", "landing")


_IDENTITY3 = np.eye(3)
_IDENTITY3.setflags(write=False)


def frozen_array(value: ArrayLike, shape: tuple[int, ...] | None = None, name: str = "array") -> FloatArray:
    """A read-only float64 copy of ``value``; ValueError naming ``name`` if its shape is not ``shape`` or it is not finite."""
    arr = np.array(value, dtype=float)
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    # the ndarray method: np.all's dispatch costs more than the test on 3-9 numbers (hot path, 100 Hz)
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _det3(a: float, b: float, c: float, d: float, e: float, f: float, g: float, h: float, i: float) -> float:
    """Determinant of the 3x3 matrix with rows (a, b, c), (d, e, f), (g, h, i) (np.linalg.det: ~7 us a call)."""
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


def _check_rotations(R: FloatArray, name: str) -> None:
    """ValueError naming ``name`` unless every (..., 3, 3) block of ``R`` is a rotation within ROTATION_TOLERANCE."""
    if R.ndim == 2:  # one matrix: the 2-D product is cheaper than the stacked one
        errors = [float(np.abs(R.T @ R - _IDENTITY3).max())]
    else:
        blocks = R.reshape(-1, 3, 3)
        errors = np.abs(np.matmul(np.transpose(blocks, (0, 2, 1)), blocks) - _IDENTITY3).max(axis=(1, 2)).tolist()
    # one conversion to Python floats for all blocks: the determinants are scalar arithmetic
    for err, entries in zip(errors, R.reshape(-1, 9).tolist()):
        det = _det3(*entries)
        if err > ROTATION_TOLERANCE or det <= 0.0:
            raise ValueError(
                f"{name} must be a rotation matrix: max|R^T R - I| = {err:.3g} "
                f"(bound {ROTATION_TOLERANCE}), det = {det:.6g} (bound > 0)"
            )


def _frozen_rotation(value: ArrayLike, name: str) -> FloatArray:
    R = frozen_array(value, (3, 3), name)
    _check_rotations(R, name)
    return R


def _checked_thrust(value: float) -> float:
    thrust = float(value)
    if not np.isfinite(thrust) or thrust < 0.0:
        raise ValueError(f"thrust_N must be finite and >= 0, got {thrust}")
    return thrust


@dataclass(frozen=True)
class LoadState:
    """Measured or nominal state of the load, paper (6), (10).

    Attributes
    ----------
    position_m : (3,) system COM position p0 [m; {E}, z down].
    rotation : (3, 3) load attitude R0, maps {F_l} coordinates to {E}.
    velocity_m_s : (3,) system COM velocity v0 [m/s; {E}].
    angular_velocity_rad_s : (3,) load angular velocity omega0 [rad/s; {F_l}].
    """

    position_m: FloatArray
    rotation: FloatArray
    velocity_m_s: FloatArray
    angular_velocity_rad_s: FloatArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_m", frozen_array(self.position_m, (3,), "position_m"))
        object.__setattr__(self, "rotation", _frozen_rotation(self.rotation, "rotation"))
        object.__setattr__(self, "velocity_m_s", frozen_array(self.velocity_m_s, (3,), "velocity_m_s"))
        object.__setattr__(
            self,
            "angular_velocity_rad_s",
            frozen_array(self.angular_velocity_rad_s, (3,), "angular_velocity_rad_s"),
        )


@dataclass(frozen=True)
class VehicleState:
    """State of one vehicle's rotational motion, paper (11).

    Attributes
    ----------
    rotation : (3, 3) vehicle attitude R_i, maps {O_i} to {E}.
    angular_velocity_rad_s : (3,) omega_i [rad/s; body {O_i}].
    thrust_N : actual thrust magnitude T_i >= 0 [N], along -R_i e3.
    """

    rotation: FloatArray
    angular_velocity_rad_s: FloatArray
    thrust_N: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "rotation", _frozen_rotation(self.rotation, "rotation"))
        object.__setattr__(
            self,
            "angular_velocity_rad_s",
            frozen_array(self.angular_velocity_rad_s, (3,), "angular_velocity_rad_s"),
        )
        object.__setattr__(self, "thrust_N", _checked_thrust(self.thrust_N))

    @classmethod
    def batch(cls, rotations: ArrayLike, angular_velocities_rad_s: ArrayLike,
              thrusts_N: ArrayLike) -> list["VehicleState"]:
        """One VehicleState per row of ``rotations`` (n, 3, 3), ``angular_velocities_rad_s`` (n, 3), ``thrusts_N`` (n,).

        Same checks and messages as the constructor, run once on the stacked arrays
        (the plant hands over every vehicle each tick; per-object checks cost ~25 us a vehicle).
        """
        R = frozen_array(rotations, None, "rotation")
        n = R.shape[0] if R.ndim == 3 else -1
        if R.shape != (n, 3, 3):
            raise ValueError(f"rotation must have shape (n, 3, 3), got {R.shape}")
        _check_rotations(R, "rotation")
        w = frozen_array(angular_velocities_rad_s, (n, 3), "angular_velocity_rad_s")
        T = np.asarray(thrusts_N, dtype=float)
        if T.shape != (n,):
            raise ValueError(f"thrust_N must have shape ({n},), got {T.shape}")
        thrusts = T.tolist()
        if not (np.isfinite(T).all() and (T >= 0.0).all()):  # one test; the scalar check words the error
            thrusts = [_checked_thrust(T_i) for T_i in thrusts]
        states = []
        for R_i, w_i, T_i in zip(R, w, thrusts):
            state = object.__new__(cls)
            # read-only views of the checked copies; one dict update, not three frozen setattrs
            state.__dict__.update(rotation=R_i, angular_velocity_rad_s=w_i, thrust_N=T_i)
            states.append(state)
        return states


@dataclass(frozen=True)
class LoadReference:
    """Desired load configuration (paper (19)): constant goal, zero velocity.

    Attributes
    ----------
    position_m : (3,) desired system COM position p_{0,d} [m; {E}].
    rotation : (3, 3) desired load attitude R_{0,d} ({F_l} -> {E}).
    mode : one of ``LOAD_REFERENCE_MODES``.
    """

    position_m: FloatArray
    rotation: FloatArray
    mode: str = "flight"

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_m", frozen_array(self.position_m, (3,), "position_m"))
        object.__setattr__(self, "rotation", _frozen_rotation(self.rotation, "rotation"))
        if self.mode not in LOAD_REFERENCE_MODES:
            raise ValueError(f"mode must be one of {LOAD_REFERENCE_MODES}, got {self.mode!r}")


def _zero3() -> FloatArray:
    z = np.zeros(3)
    z.setflags(write=False)
    return z


_ZERO3 = _zero3()


@dataclass(frozen=True)
class VehicleCommand:
    """Set-point for one vehicle's inner loop, paper (45), (46), (23).

    Attributes
    ----------
    rotation_cmd : (3, 3) commanded attitude R_bar_i ({O_i,d} -> {E}).
    body_rate_cmd_rad_s : (3,) desired body rate (R_bar_i^T dR_bar_i/dt)^vee
        [rad/s; commanded body frame].
    thrust_N : commanded thrust magnitude T_i >= 0 [N].
    angular_accel_cmd_rad_s2 : (3,) derivative of ``body_rate_cmd_rad_s``
        [rad/s^2; commanded body frame], feed-forward, zero if unknown.
    """

    rotation_cmd: FloatArray
    body_rate_cmd_rad_s: FloatArray
    thrust_N: float
    angular_accel_cmd_rad_s2: FloatArray = field(default_factory=_zero3)

    def __post_init__(self) -> None:
        object.__setattr__(self, "rotation_cmd", _frozen_rotation(self.rotation_cmd, "rotation_cmd"))
        object.__setattr__(
            self, "body_rate_cmd_rad_s", frozen_array(self.body_rate_cmd_rad_s, (3,), "body_rate_cmd_rad_s")
        )
        object.__setattr__(
            self,
            "angular_accel_cmd_rad_s2",
            frozen_array(self.angular_accel_cmd_rad_s2, (3,), "angular_accel_cmd_rad_s2"),
        )
        object.__setattr__(self, "thrust_N", _checked_thrust(self.thrust_N))

    @classmethod
    def trusted(
        cls, rotation_cmd: FloatArray, body_rate_cmd_rad_s: FloatArray, thrust_N: float,
        angular_accel_cmd_rad_s2: FloatArray | None = None,
    ) -> "VehicleCommand":
        """Build without validation, for the allocation hot path whose outputs
        are orthonormal by construction (saves ~20 us per vehicle per tick)."""
        obj = object.__new__(cls)
        # one dict update instead of four frozen-dataclass object.__setattr__ calls;
        # the zero feed-forward is shared (read-only)
        obj.__dict__.update(
            rotation_cmd=rotation_cmd, body_rate_cmd_rad_s=body_rate_cmd_rad_s, thrust_N=float(thrust_N),
            angular_accel_cmd_rad_s2=_ZERO3 if angular_accel_cmd_rad_s2 is None else angular_accel_cmd_rad_s2)
        return obj

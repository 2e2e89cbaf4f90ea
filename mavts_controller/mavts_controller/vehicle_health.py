"""Vehicle health from telemetry: commanded thrust against reported thrust (ROS-free).

Every vehicle reports the thrust its rotors produce (``VehicleState.thrust_N``). A healthy
vehicle's thrust follows the controller's thrust command through its actuator,
``G(s) = e^{-tau_a s}/(1 + T_a s)`` on the rotor speed (sec. 5.1.1); for the small
changes between two ticks the thrust, proportional to the speed squared, follows with the
same time constant. The monitor runs that lag on the commands (the *expected* thrust) and
compares it with the report. Per tick and vehicle, with ``ratio = reported / expected``:

* the *common* ratio is the median over the judged vehicles: while the vehicles' attitude
  loops work hard, their rotor speeds swing, and the lagged speeds squared add up to less
  thrust than the command on every vehicle alike;
  a failure is one vehicle falling short of the others;
* a vehicle is judged when its expected thrust is at least ``min_expected_thrust_N`` (a
  vehicle asked for nearly nothing says nothing) and its command is below
  ``saturation_fraction`` of T_m (at the top the mixer gives up thrust for roll and pitch
  torque: after a failure the others are driven there) and its thrust axis
  is within ``max_attitude_error_rad`` of the commanded one (a vehicle being turned hard may
  clip its rotors at the bottom and lose thrust for the torque, also by design);
* it is **suspect** when its shortfall against the common ratio,
  ``1 - ratio / common``, exceeds ``shortfall_fraction`` and is more than ``shortfall_N``;
* it is **failed** after ``persistence_ticks`` suspect ticks in a row; its remaining
  capacity is ``ratio / common`` of that tick (about 0.2 for lost rotors whose speed is still
  decaying, about 0.65 for a vehicle left with half its thrust, still settling).

The monitor reports the first failure and then stops: the controller's precomputed cases
cover one failed vehicle, and with one down the others fly at very unequal thrusts, where
thrust lag and mixer clipping make a healthy vehicle fall 20 % short for a few ticks (seen in
the fault runs): a second failure is not detected.

Why these numbers (``HealthSettings`` defaults, ``paper_6quad``, T_a = 41 ms, 10 ms ticks):
lost rotors lose thrust as ``exp(-2t/T_a)``, 39 % after one tick; half thrust loses 12 %
after one tick, 21 % after two and 29 % after three. On the fault-free paper run (seed 0,
40 s, checked by ``test_faults_vehicle``) the shortfall of the judged vehicles against the
common ratio stays below 10 %, so a threshold of 20 % held for three ticks has twice that as
margin. Detection is then due 30 ms (lost rotors) and 40-50 ms (half thrust) after the fault:
about one T_a, well inside one MPC sample (0.1 s).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

COMMON_MODE_MIN = 0.5
"""The common thrust ratio (median over the judged vehicles) is used down to this value: a
fleet-wide drop beyond it is no single vehicle's failure and is not explained away."""


@dataclass(frozen=True)
class HealthSettings:
    """Thresholds of :class:`VehicleHealthMonitor`.

    Attributes
    ----------
    time_constant_s : T_a of the vehicles' actuators [s].
    max_thrust_N : T_m of the vehicles [N].
    shortfall_N : smallest shortfall that counts [N].
    shortfall_fraction : smallest shortfall against the common ratio, 1 - ratio/common [-].
    persistence_ticks : suspect ticks in a row that make a failure [-].
    min_expected_thrust_N : below this expected thrust a vehicle is not judged [N].
    saturation_fraction : a vehicle commanded at least this fraction of T_m is not judged: its
        mixer gives up thrust for roll and pitch torque there, by design [-].
    max_attitude_error_rad : a vehicle whose thrust axis is farther than this from its command
        is not judged: its attitude loop is turning it, and the mixer may give up thrust for that [rad].
    """

    time_constant_s: float
    max_thrust_N: float
    shortfall_N: float = 1.5
    shortfall_fraction: float = 0.2
    persistence_ticks: int = 3
    min_expected_thrust_N: float = 3.0
    saturation_fraction: float = 0.9
    max_attitude_error_rad: float = 0.1

    def __post_init__(self) -> None:
        for name in ("time_constant_s", "max_thrust_N", "shortfall_N", "min_expected_thrust_N",
                     "max_attitude_error_rad"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"HealthSettings.{name} = {value} must be finite and > 0")
        if not 0.0 < self.saturation_fraction <= 1.0:
            raise ValueError(f"HealthSettings.saturation_fraction = {self.saturation_fraction} must be in (0, 1]")
        if not 0.0 < self.shortfall_fraction < 1.0:
            raise ValueError(f"HealthSettings.shortfall_fraction = {self.shortfall_fraction} must be in (0, 1)")
        if not (isinstance(self.persistence_ticks, int) and self.persistence_ticks >= 1):
            raise ValueError(f"HealthSettings.persistence_ticks = {self.persistence_ticks!r} must be an int >= 1")


@dataclass(frozen=True)
class VehicleFailure:
    """One vehicle found failed.

    Attributes
    ----------
    vehicle : its index (order of the airframe's ``vehicle_positions_m``).
    t_s : time of the tick that confirmed it [s].
    first_suspect_t_s : time of the first of the suspect ticks in a row [s].
    capacity : ratio / common ratio in the confirming tick [-] (0 = no thrust).
    expected_thrust_N, reported_thrust_N : the two thrusts of that tick [N].
    """

    vehicle: int
    t_s: float
    first_suspect_t_s: float
    capacity: float
    expected_thrust_N: float
    reported_thrust_N: float


class VehicleHealthMonitor:
    """Per-vehicle thrust check; call :meth:`update` once per control tick.

    Parameters
    ----------
    n : number of vehicles.
    settings : thresholds.
    """

    def __init__(self, n: int, settings: HealthSettings) -> None:
        if not (isinstance(n, int) and n >= 1):
            raise ValueError(f"n = {n!r} must be an int >= 1")
        self.n, self.settings = n, settings
        self._expected: FloatArray | None = None
        self._last_command: FloatArray | None = None
        self._t_s = -math.inf
        self._suspect = np.zeros(n, dtype=int)
        self._first_suspect = np.full(n, math.nan)
        self._judged = np.ones(n, dtype=bool)
        self.failures: list[VehicleFailure] = []
        self.shortfall_fraction = np.zeros(n)
        """(n,) (expected - reported) / expected of the last tick, 0 where not judged [-]."""

    def update(self, t_s: float, reported_thrust_N: ArrayLike, commanded_thrust_N: ArrayLike | None,
               attitude_error_rad: ArrayLike | None = None) -> list[VehicleFailure]:
        """Judge one tick: the reported thrusts now, the commands held since the last tick, and
        the angle between each vehicle's reported and commanded thrust axis [rad] (None: not known).

        Returns the failures confirmed in this tick (usually none). A call at the same or an
        earlier time than the last one is ignored (a repeated tick carries no new data).
        """
        reported = np.asarray(reported_thrust_N, dtype=float).reshape(-1)
        if reported.shape != (self.n,) or not np.all(np.isfinite(reported)):
            raise ValueError(f"reported_thrust_N must be {self.n} finite values, got {reported.tolist()}")
        t_s = float(t_s)
        if t_s <= self._t_s:
            return []
        dt = t_s - self._t_s
        self._t_s = t_s
        if self._expected is None or self._last_command is None:
            self._expected = reported.copy()  # no command yet: the first report is the start
        else:
            a = math.exp(-dt / self.settings.time_constant_s)
            self._expected = a * self._expected + (1.0 - a) * self._last_command
        if commanded_thrust_N is not None:
            command = np.asarray(commanded_thrust_N, dtype=float).reshape(-1)
            if command.shape != (self.n,):
                raise ValueError(f"commanded_thrust_N must have {self.n} values, got {command.shape}")
            self._last_command = command.copy()
        s = self.settings
        judged = self._judged & (self._expected >= s.min_expected_thrust_N)
        if self._last_command is not None:
            judged &= self._last_command < s.saturation_fraction * s.max_thrust_N
        if attitude_error_rad is not None:
            judged &= np.asarray(attitude_error_rad, dtype=float).reshape(self.n) <= s.max_attitude_error_rad
        ratio = np.where(judged, reported / np.maximum(self._expected, s.min_expected_thrust_N), 1.0)
        # common mode: every vehicle's thrust lags alike while its attitude loop works hard
        common = float(np.clip(np.median(ratio[judged]), COMMON_MODE_MIN, 1.0)) if judged.any() else 1.0
        self.shortfall_fraction = np.where(judged, 1.0 - ratio / common, 0.0)
        shortfall = common * self._expected - reported
        suspect = judged & (self.shortfall_fraction > s.shortfall_fraction) & (shortfall > s.shortfall_N)
        started = suspect & (self._suspect == 0)
        self._first_suspect[started] = t_s
        self._suspect = np.where(suspect, self._suspect + 1, 0)
        confirmed = []
        for i in np.nonzero(self._suspect >= s.persistence_ticks)[0].tolist():
            failure = VehicleFailure(vehicle=i, t_s=t_s, first_suspect_t_s=float(self._first_suspect[i]),
                                     capacity=float(max(0.0, 1.0 - self.shortfall_fraction[i])),
                                     expected_thrust_N=float(self._expected[i]),
                                     reported_thrust_N=float(reported[i]))
            self.failures.append(failure)
            confirmed.append(failure)
        if confirmed:
            # one failure is watched for: the loss cases cover one vehicle, and with one vehicle
            # down the others fly at unequal, partly saturated thrusts where this test is not sharp
            self._judged[:] = False
            self._suspect[:] = 0
        return confirmed

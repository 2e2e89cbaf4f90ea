"""Vehicle health from telemetry: commanded thrust against reported thrust (ROS-free).

Every vehicle reports the thrust its rotors produce (``VehicleState.thrust_N``). A healthy
vehicle's thrust follows the controller's thrust command through its actuator,
``G(s) = e^{-tau_a s}/(1 + T_a s)`` on the rotor speed (sec. 5.1.1); for the small
changes between two ticks the thrust, proportional to the speed squared, follows with the
same time constant. The monitor runs that lag on the commands (the *expected* thrust) and
compares it with the report:

* a vehicle is **suspect** in a tick when the expected thrust is at least
  ``min_expected_thrust_N`` (a vehicle asked for nearly nothing says nothing) and the
  shortfall ``expected - reported`` exceeds ``max(shortfall_N, shortfall_fraction * expected)``;
* it is **failed** after ``persistence_ticks`` suspect ticks in a row; its remaining
  capacity is the ratio reported/expected of that last tick (0 for lost rotors, about 0.6
  for a vehicle that kept half its thrust, whose speed is still settling).

Why these numbers (``HealthSettings`` defaults, ``paper_6quad``, T_a = 41 ms, 10 ms ticks):
lost rotors lose thrust as ``exp(-2t/T_a)``, 39 % after one tick; half thrust loses 12 %
after one tick and 21 % after two. On the fault-free paper run the shortfall never exceeds
a few per cent of the command (the lag model's only errors are the rotor-speed
nonlinearity and mixer saturation), so 15 % plus 1.5 N is far above it, and three ticks
in a row are needed before a single odd sample can trigger anything. Detection is then
due 30-50 ms after the fault: about one T_a, well inside one MPC sample (0.1 s).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class HealthSettings:
    """Thresholds of :class:`VehicleHealthMonitor`.

    Attributes
    ----------
    time_constant_s : T_a of the vehicles' actuators [s].
    shortfall_N : smallest shortfall that counts [N].
    shortfall_fraction : smallest shortfall as a fraction of the expected thrust [-].
    persistence_ticks : suspect ticks in a row that make a failure [-].
    min_expected_thrust_N : below this expected thrust a vehicle is not judged [N].
    """

    time_constant_s: float
    shortfall_N: float = 1.5
    shortfall_fraction: float = 0.15
    persistence_ticks: int = 3
    min_expected_thrust_N: float = 3.0

    def __post_init__(self) -> None:
        for name in ("time_constant_s", "shortfall_N", "min_expected_thrust_N"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"HealthSettings.{name} = {value} must be finite and > 0")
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
    capacity : reported / expected thrust in the confirming tick [-] (0 = no thrust).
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
        self._gain = np.ones(n)  # commanded -> produced thrust of a vehicle known to be weakened
        self.failures: list[VehicleFailure] = []

    def expect(self, vehicle: int, capacity: float | None) -> None:
        """After a reconfiguration: the vehicle now gives ``capacity`` times its command, or is
        no longer judged (``None``: lost, nothing left to watch)."""
        if capacity is None:
            self._judged[vehicle] = False
        else:
            self._gain[vehicle] = float(capacity)

    def update(self, t_s: float, reported_thrust_N: ArrayLike,
               commanded_thrust_N: ArrayLike | None) -> list[VehicleFailure]:
        """Judge one tick: the reported thrusts now, the commands held since the last tick.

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
            self._expected = a * self._expected + (1.0 - a) * self._gain * self._last_command
        if commanded_thrust_N is not None:
            command = np.asarray(commanded_thrust_N, dtype=float).reshape(-1)
            if command.shape != (self.n,):
                raise ValueError(f"commanded_thrust_N must have {self.n} values, got {command.shape}")
            self._last_command = command.copy()
        s = self.settings
        shortfall = self._expected - reported
        suspect = (self._judged & (self._expected >= s.min_expected_thrust_N)
                   & (shortfall > np.maximum(s.shortfall_N, s.shortfall_fraction * self._expected)))
        started = suspect & (self._suspect == 0)
        self._first_suspect[started] = t_s
        self._suspect = np.where(suspect, self._suspect + 1, 0)
        confirmed = []
        for i in np.nonzero(self._suspect >= s.persistence_ticks)[0].tolist():
            failure = VehicleFailure(vehicle=i, t_s=t_s, first_suspect_t_s=float(self._first_suspect[i]),
                                     capacity=float(max(0.0, reported[i]) / self._expected[i]),
                                     expected_thrust_N=float(self._expected[i]),
                                     reported_thrust_N=float(reported[i]))
            self._judged[i] = False  # reported once; the controller decides what it means
            self._suspect[i] = 0
            self.failures.append(failure)
            confirmed.append(failure)
        return confirmed

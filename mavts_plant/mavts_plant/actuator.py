"""Rotor actuator dynamics: first order plus time delay, G(s) = e^{-tau_a s} / (1 + T_a s) (Section 5.1.1).

The state is the rotor speed [rad/s]; the input is the commanded rotor speed, held
constant over each plant step of length h (zero-order hold). The discretisation is
exact for that input, including a delay that is not a multiple of h.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PAPER_TIME_CONSTANT_S = 0.041
PAPER_DELAY_S = 0.0015
# The step is split as tau_a = d h + theta; theta within this of h counts as a whole step
# (floating-point 0.0015 / 0.0005 must give d = 3, theta = 0, not d = 2, theta = h).
_DELAY_SPLIT_TOL_S = 1e-12


@dataclass(frozen=True)
class ActuatorParams:
    """Parameters of the rotor-speed actuator.

    Attributes
    ----------
    time_constant_s : float
        T_a [s] (paper: 0.041 s for a 12-inch rotor, [40]; campaign values 0.021..0.07 s).
    delay_s : float
        tau_a [s] (paper: 0.0015 s).
    """

    time_constant_s: float = PAPER_TIME_CONSTANT_S
    delay_s: float = PAPER_DELAY_S

    def __post_init__(self) -> None:
        if not (np.isfinite(self.time_constant_s) and self.time_constant_s > 0.0):
            raise ValueError(f"actuator time_constant_s = {self.time_constant_s} must be > 0")
        if not (np.isfinite(self.delay_s) and 0.0 <= self.delay_s <= 0.1):
            raise ValueError(f"actuator delay_s = {self.delay_s} must be in [0, 0.1] s")


@dataclass(frozen=True)
class ActuatorDiscretisation:
    """x[k+1] = a x[k] + b_late u[k-d] + b_early u[k-d-1], for a ZOH input with step h.

    ``delay_steps`` = d, so a delay line of d + 1 past inputs (u[k-1] .. u[k-d-1]) is kept.
    """

    a: float
    b_late: float
    b_early: float
    delay_steps: int

    @property
    def history_length(self) -> int:
        return self.delay_steps + 1


def discretise(params: ActuatorParams, h_s: float) -> ActuatorDiscretisation:
    """Exact discretisation of the first-order-plus-delay actuator for a ZOH input.

    Notes
    -----
    With tau_a = d h + theta (0 <= theta < h), over [kh, (k+1)h) the delayed input equals
    u[k-d-1] for the first theta seconds and u[k-d] afterwards, so

    .. math::
        x_{k+1} = e^{-h/T} x_k + (e^{-(h-\\theta)/T} - e^{-h/T})\\,u_{k-d-1}
                  + (1 - e^{-(h-\\theta)/T})\\,u_{k-d}.
    """
    if not (np.isfinite(h_s) and h_s > 0.0):
        raise ValueError(f"plant step h_s = {h_s} must be > 0")
    d = int(np.floor(params.delay_s / h_s + _DELAY_SPLIT_TOL_S / h_s))
    theta = max(params.delay_s - d * h_s, 0.0)
    T = params.time_constant_s
    a = float(np.exp(-h_s / T))
    late = float(np.exp(-(h_s - theta) / T))
    return ActuatorDiscretisation(a=a, b_late=1.0 - late, b_early=late - a, delay_steps=d)


class FirstOrderDelayActuator:
    """Numeric actuator bank (any shape of channels) with a ring-buffer delay line.

    The plant compiles the same recursion (:func:`discretise`) into its step
    Function; this class is the reference used by the tests and by anyone who
    wants one actuator without the plant.
    """

    def __init__(self, params: ActuatorParams, h_s: float, initial_value: np.ndarray | float = 0.0) -> None:
        self.disc = discretise(params, h_s)
        self.h_s = h_s
        x0 = np.array(initial_value, dtype=float)
        self._x = x0.copy()
        # Ring buffer of the last d + 1 inputs; slot _head holds u[k-1].
        self._history = np.repeat(x0[None, ...], self.disc.history_length, axis=0)
        self._head = 0

    @property
    def output(self) -> np.ndarray:
        return self._x.copy()

    def step(self, command: np.ndarray | float) -> np.ndarray:
        """Advance one step h with ``command`` = u[k] held; returns x[k+1]."""
        u_k = np.broadcast_to(np.asarray(command, dtype=float), self._x.shape)
        d, L = self.disc.delay_steps, self.disc.history_length
        # u[k-j] for j >= 1 sits at slot (head + j - 1) mod L.
        u_late = u_k if d == 0 else self._history[(self._head + d - 1) % L]
        u_early = self._history[(self._head + d) % L]
        self._x = self.disc.a * self._x + self.disc.b_late * u_late + self.disc.b_early * u_early
        self._head = (self._head - 1) % L
        self._history[self._head] = u_k
        return self._x.copy()

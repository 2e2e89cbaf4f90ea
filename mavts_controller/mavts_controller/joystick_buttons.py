"""Joystick buttons -> flight-mode requests: take-off, land, hold, emergency stop (ROS-free).

A button acts when it is pressed (its value goes from 0 to non-zero between
two Joy messages), not while it is held, so one press is one request and a
stuck button does not repeat it. The requests go through the same mode
machine as the ``set_mode`` service (:meth:`DecisionLogic.request_mode`).

Emergency stop requests LANDING from any mode (a carried load cannot simply
drop its motors) and latches: until the load is on the ground again (IDLE),
the joystick's take-off and hold buttons are refused, so a stray press
cannot cancel the emergency landing. The ``set_mode`` service is not
latched: it is the operator's deliberate command.

No dead-man button: the sticks only move the goal while pressed away from
centre (released sticks leave the goal where it is, the load holds it), and
the buttons act once per press; a lost joystick therefore leaves the load
holding its last goal, which is the safe state here.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from mavts_controller.decision import FlightMode

UNUSED = -1  # a button index that maps no action


@dataclass(frozen=True)
class ButtonMap:
    """Button indices in ``sensor_msgs/Joy.buttons`` per action (:data:`UNUSED` = not mapped).

    The defaults are the Xbox-style layout of the Linux joystick driver
    (``joy_linux``/SDL: 0 A, 1 B, 2 X, 3 Y, 6 back/select).
    """

    takeoff: int = 0
    land: int = 1
    hold: int = 2
    emergency_stop: int = 6

    def __post_init__(self) -> None:
        used = {}
        for action, index in self.actions():
            if not isinstance(index, int) or isinstance(index, bool) or index < UNUSED:
                raise ValueError(f"joystick button for {action} must be an index >= 0 or {UNUSED}, got {index!r}")
            if index != UNUSED and index in used:
                raise ValueError(f"joystick button {index} is mapped twice: {used[index]} and {action}")
            used[index] = action

    def actions(self) -> tuple[tuple[str, int], ...]:
        """(action, button index), emergency stop first: it wins over a simultaneous press."""
        return (("emergency_stop", self.emergency_stop), ("land", self.land), ("hold", self.hold),
                ("takeoff", self.takeoff))


ACTION_MODES = {"emergency_stop": FlightMode.LANDING, "land": FlightMode.LANDING, "hold": FlightMode.HOLD,
                "takeoff": FlightMode.TAKEOFF}
LATCHED_ACTIONS = frozenset({"takeoff", "hold"})


@dataclass
class JoystickButtons:
    """Edge detection and the emergency-stop latch over successive ``Joy.buttons`` arrays."""

    buttons: ButtonMap = field(default_factory=ButtonMap)
    emergency_latched: bool = False
    _previous: tuple[int, ...] = ()

    def pressed(self, values: Sequence[int]) -> list[str]:
        """Actions whose button went from released to pressed since the last message (emergency stop first)."""
        current = tuple(int(v) for v in values)
        before = self._previous
        self._previous = current
        found = []
        for action, index in self.buttons.actions():
            if index == UNUSED or index >= len(current):
                continue
            was = before[index] if index < len(before) else 0
            if current[index] and not was:
                found.append(action)
        return found

    def request(self, action: str, mode: FlightMode) -> tuple[FlightMode | None, str]:
        """(mode to request or None, reason) for a pressed ``action`` while the decision is in ``mode``."""
        if mode == FlightMode.IDLE:
            self.emergency_latched = False  # on the ground: the emergency is over
        if action == "emergency_stop":
            if mode == FlightMode.IDLE:
                return None, "emergency stop: already on the ground (IDLE)"
            self.emergency_latched = True
            return ACTION_MODES[action], "emergency stop: landing now"
        if self.emergency_latched and action in LATCHED_ACTIONS:
            return None, f"{action} refused: emergency stop latched until the load is on the ground (IDLE)"
        return ACTION_MODES[action], action

"""Rows of the fault table and their results.

A :class:`FaultCase` states what the system promises for one fault (how it is detected, within what time, what
each part does, how it recovers, which test shows it) and how to inject it; running it gives a
:class:`FaultResult` judged from what the system published or recorded, never from the harness's own intent.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

CATEGORIES = ("node", "link", "can", "solver", "sensor", "operator", "vehicle", "disturbance")
"""The kinds of fault, in the order the table lists them."""


@dataclass(frozen=True)
class FaultContext:
    """Where and how one row runs.

    Attributes
    ----------
    out_dir : directory for the row's own outputs (recordings, logs); created by the runner.
    seed : seed of every random draw of the injection and of the scenario.
    """

    out_dir: Path
    seed: int = 0


@dataclass
class FaultResult:
    """What one injection showed. The JSON row of ``scripts/mavts faults --json``.

    Attributes
    ----------
    name, category : the row (``category`` one of :data:`CATEGORIES`).
    injected : the fault was really applied (e.g. the process was stopped, frames were corrupted).
    detected : the system itself reported the fault (a status, a counter, a mode), read from its outputs.
    detection_time_s : from injection to the first report [s]; None where not detected or not timed.
    behaviour_held : every promised reaction happened and no constraint the row names was violated.
    recovered : the system returned to normal operation by itself after the fault ended (True where the
        row's promise is a safe end state instead, e.g. a landing, and that state was reached).
    min_obstacle_clearance_m : smallest load-obstacle surface distance during the fault [m]; None without
        obstacle or without flight.
    lost : frames or messages lost or dropped during the fault (None where not applicable).
    margins : smallest constraint margins during the fault (name -> value, positive = inside).
    detail : one line saying what was seen, for the table.
    """

    name: str
    category: str
    injected: bool
    detected: bool
    detection_time_s: float | None
    behaviour_held: bool
    recovered: bool
    min_obstacle_clearance_m: float | None = None
    lost: int | None = None
    margins: dict[str, float] = field(default_factory=dict)
    detail: str = ""
    seed: int = 0

    def __post_init__(self) -> None:
        if self.category not in CATEGORIES:
            raise ValueError(f"category {self.category!r} is not one of {', '.join(CATEGORIES)}")

    @property
    def passed(self) -> bool:
        """The row holds: injected, detected, behaviour held and recovered."""
        return self.injected and self.detected and self.behaviour_held and self.recovered

    def to_json(self) -> dict[str, Any]:
        row = asdict(self)
        for key in ("detection_time_s", "min_obstacle_clearance_m"):
            value = row[key]
            if value is not None and not math.isfinite(value):
                row[key] = None  # JSON has no inf/NaN
        row["margins"] = {k: (v if math.isfinite(v) else None) for k, v in row["margins"].items()}
        row["passed"] = self.passed
        return row


@dataclass(frozen=True)
class FaultCase:
    """One row of the fault table: the promise and the injection.

    Attributes
    ----------
    name : unique, snake_case (``--only NAME``).
    category : one of :data:`CATEGORIES`.
    fault : what is injected, in words.
    detection : how the system detects it, and the bound (``within 50 ms``).
    reaction : what each part does.
    recovery : how it recovers (or the safe end state).
    test : the test that asserts the row (``test/test_faults_x.py::test_y``).
    run : the injection; returns the result judged from the system's outputs.
    where : ``offline`` (simulator or ROS-free endpoints) or ``hil`` (the node graph).
    """

    name: str
    category: str
    fault: str
    detection: str
    reaction: str
    recovery: str
    test: str
    run: Callable[[FaultContext], FaultResult]
    where: str = "offline"

    def __post_init__(self) -> None:
        if self.category not in CATEGORIES:
            raise ValueError(f"category {self.category!r} is not one of {', '.join(CATEGORIES)}")
        if self.where not in ("offline", "hil"):
            raise ValueError(f"where {self.where!r} is not offline or hil")

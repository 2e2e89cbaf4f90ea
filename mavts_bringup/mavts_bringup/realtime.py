"""Real-time scheduling of the HIL control path (SCHED_FIFO), when the machine allows it.

The control path is plant -> controller -> Swarmlink: the setpoint frame of a
tick goes out when a load-state sample has crossed three Python processes.
Under the default scheduler (SCHED_OTHER) on a 2-core machine these share the
cores with the recorder, the operator, the decision node and the NMPC worker,
and the tick-to-tick jitter on the bus is 4-7 ms p99 (target 2 ms). Running
the control path under SCHED_FIFO, as a real-time control computer would, gives
under 2 ms (docs/hil.md, "Real-time scheduling"; figures in docs/results.md).

Linux keeps 5 % of every second for non-real-time tasks
(/proc/sys/kernel/sched_rt_runtime_us), so a runaway node cannot lock the machine.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

DEFAULT_PRIORITY = 20
"""SCHED_FIFO priority of the control path with ``auto`` (1..99; kernel threads use 50)."""
CONTROL_PATH_EXECUTABLES = frozenset({"plant", "controller", "swarmlink_hil", "swarmlink", "vehicle_bridge",
                                      "can_hub"})
"""Executables on the path from a load-state sample to its setpoint frame (``can_hub``: the mavts_tcp bus)."""


@dataclass(frozen=True)
class Scheduling:
    """What the graph's control path runs under.

    Attributes
    ----------
    priority : SCHED_FIFO priority, 0 = the default scheduler.
    reason : why it is not real-time (empty when it is, or when it was turned off).
    """

    priority: int
    reason: str = ""

    @property
    def policy(self) -> str:
        return "SCHED_FIFO" if self.priority > 0 else "SCHED_OTHER"

    def for_executable(self, executable: str) -> int:
        """Priority for one node process (0: default scheduler)."""
        return self.priority if executable in CONTROL_PATH_EXECUTABLES else 0

    def describe(self) -> str:
        if self.priority > 0:
            return f"{self.policy} priority {self.priority} for {', '.join(sorted(CONTROL_PATH_EXECUTABLES))}"
        return f"{self.policy}" + (f" ({self.reason})" if self.reason else "")

    def as_dict(self) -> dict[str, object]:
        return {"policy": self.policy, "priority": self.priority, "reason": self.reason,
                "control_path": sorted(CONTROL_PATH_EXECUTABLES) if self.priority > 0 else []}


def parse_priority(text: str) -> int | None:
    """``--realtime-priority``: ``auto`` -> None, ``off`` -> 0, else an int in [1, 99].

    Raises ValueError naming the option and the bound.
    """
    if text == "auto":
        return None
    if text == "off":
        return 0
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"--realtime-priority {text!r} must be auto, off or an integer in [1, 99]") from None
    if not 1 <= value <= 99:
        raise ValueError(f"--realtime-priority {value} must be in [1, 99] (or auto, off)")
    return value


def choose_scheduling(requested: int | None) -> Scheduling:
    """Probe whether this process may use SCHED_FIFO at the requested priority.

    ``requested`` None (auto) means ``DEFAULT_PRIORITY`` if permitted, else the
    default scheduler with the reason; an explicit priority that is refused
    raises PermissionError (the user asked for it).
    """
    if requested == 0:
        return Scheduling(0, "turned off (--realtime-priority off)")
    priority = DEFAULT_PRIORITY if requested is None else requested
    if not hasattr(os, "sched_setscheduler"):
        if requested is not None:
            raise PermissionError("--realtime-priority: this platform has no sched_setscheduler")
        return Scheduling(0, "no sched_setscheduler on this platform")
    previous = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as error:  # EPERM without CAP_SYS_NICE / an RLIMIT_RTPRIO below the priority
        if requested is not None:
            raise PermissionError(f"--realtime-priority {priority}: SCHED_FIFO refused ({error.strerror}); "
                                  "run with CAP_SYS_NICE or raise RLIMIT_RTPRIO, or use auto/off") from error
        return Scheduling(0, f"SCHED_FIFO not permitted: {error.strerror}")
    finally:
        os.sched_setscheduler(0, previous[0], previous[1])  # the orchestrator itself stays as it was
    return Scheduling(priority)


def enter_realtime(priority: int) -> None:
    """In a child before exec: switch to SCHED_FIFO at ``priority`` (0: do nothing)."""
    if priority > 0:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))

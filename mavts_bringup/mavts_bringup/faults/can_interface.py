"""``mavts_faulty``: the CAN injector as a python-can interface, for faults in node processes.

mavts_bringup registers this class under python-can's entry point group ``can.interface``, so a node started
with ``can_interface:=mavts_faulty`` opens it like any other python-can interface: the node's code does not
change. It is python-can's ``virtual`` bus (same channel names, in-process only) behind a
:class:`~mavts_bringup.faults.can_bus.FaultyBus`. The faults are named in the environment variable
``MAVTS_CAN_FAULTS``, a comma-separated list of ``kind:duration_s`` (kinds of
:class:`~mavts_bringup.faults.can_bus.FaultKind`, e.g. ``send_error:0.5,gone:1.0``); each ``SIGUSR1`` the
process receives starts the next one at once, for its duration, on every bus of the process. While a
``gone`` fault runs, opening the bus raises ``OSError`` (ENODEV) as a missing SocketCAN device does. The
random draws are seeded by ``MAVTS_CAN_FAULTS_SEED`` (default 0).
"""
from __future__ import annotations

import os
import signal
import threading
import time

import can

from mavts_bringup.faults.can_bus import CanFault, FaultKind, FaultyBus, Injector

FAULTS_ENV = "MAVTS_CAN_FAULTS"
SEED_ENV = "MAVTS_CAN_FAULTS_SEED"
TRIGGER_SIGNAL = signal.SIGUSR1


def parse_plan(text: str) -> list[tuple[FaultKind, float]]:
    """``kind:duration_s,...`` -> [(kind, duration_s)]; ValueError names the bad entry."""
    plan = []
    for entry in filter(None, (part.strip() for part in text.split(","))):
        kind, _, duration = entry.partition(":")
        try:
            plan.append((FaultKind(kind), float(duration)))
        except ValueError:
            raise ValueError(f"{FAULTS_ENV}: {entry!r} is not kind:duration_s with kind one of "
                             f"{', '.join(k.value for k in FaultKind)}") from None
        if not plan[-1][1] > 0.0:
            raise ValueError(f"{FAULTS_ENV}: {entry!r}: duration_s must be > 0")
    return plan


class _ProcessFaults:
    """The plan of this process, its one injector (shared by every bus) and the signal that steps it."""

    def __init__(self) -> None:
        self.plan = parse_plan(os.environ.get(FAULTS_ENV, ""))
        self.injector = Injector("process", (), time.monotonic, int(os.environ.get(SEED_ENV, "0")))
        self.started = 0
        signal.signal(TRIGGER_SIGNAL, self._start_next)

    def _start_next(self, _signum: int, _frame: object) -> None:
        if self.started >= len(self.plan):
            return
        kind, duration_s = self.plan[self.started]
        now_s = time.monotonic()
        self.injector.faults = (CanFault(kind, now_s, now_s + duration_s),)
        self.injector.record(f"start_{kind.value}")
        self.started += 1


_process: _ProcessFaults | None = None
_lock = threading.Lock()


def process_faults() -> _ProcessFaults:
    global _process
    with _lock:
        if _process is None:
            _process = _ProcessFaults()
        return _process


class FaultyVirtualBus(FaultyBus):
    """python-can interface ``mavts_faulty`` (see the module docstring)."""

    def __init__(self, channel: str, receive_own_messages: bool = False, **_options: object) -> None:
        injector = process_faults().injector
        injector.refuse_open_if_gone(channel)
        super().__init__(can.Bus(interface="virtual", channel=channel, receive_own_messages=receive_own_messages),
                         injector)

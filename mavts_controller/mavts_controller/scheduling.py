"""Rate-monotonic priority among real-time processes (ROS-free, no imports beyond ``os``)."""
from __future__ import annotations

import os


def yield_one_priority() -> int | None:
    """Under SCHED_FIFO, drop this process one priority below its current one (SCHED_OTHER from 1).

    For work that must not hold a core the running 100 Hz control path needs: the NMPC worker's
    10 Hz solves, a respawned node's start-up. Lowering one's own priority needs no privilege.
    Returns the new priority (0: SCHED_OTHER), None when the process was not real-time.
    """
    if not hasattr(os, "sched_getscheduler") or os.sched_getscheduler(0) != os.SCHED_FIFO:
        return None
    priority = os.sched_getparam(0).sched_priority
    if priority > 1:
        os.sched_setparam(0, os.sched_param(priority - 1))
        return priority - 1
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return 0

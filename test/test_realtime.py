"""Real-time scheduling of the HIL control path (mavts_bringup.realtime, hil_cli.child_setup)."""
from __future__ import annotations

import functools
import os
import subprocess
import sys

import pytest
from mavts_bringup.hil_cli import child_setup
from mavts_bringup.realtime import (CONTROL_PATH_EXECUTABLES, DEFAULT_PRIORITY, Scheduling, choose_scheduling,
                                    parse_priority)

PRINT_POLICY = "import os; print(os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)"


def fifo_permitted() -> bool:
    return choose_scheduling(None).priority > 0


def test_priority_option_parsing() -> None:
    assert parse_priority("auto") is None and parse_priority("off") == 0 and parse_priority("42") == 42
    for bad in ("0", "100", "-3", "fast", ""):
        with pytest.raises(ValueError, match="--realtime-priority"):
            parse_priority(bad)


def test_only_the_control_path_goes_real_time() -> None:
    scheduling = Scheduling(30)
    assert {scheduling.for_executable(e) for e in CONTROL_PATH_EXECUTABLES} == {30}
    assert scheduling.for_executable("recorder") == scheduling.for_executable("operator") == 0
    assert scheduling.for_executable("decision") == 0
    assert Scheduling(0, "why").as_dict() == {"policy": "SCHED_OTHER", "priority": 0, "reason": "why",
                                              "control_path": []}


def test_off_and_auto_leave_the_orchestrator_as_it_was() -> None:
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    assert choose_scheduling(0).priority == 0
    auto = choose_scheduling(None)
    assert auto.priority in (0, DEFAULT_PRIORITY)
    assert auto.priority > 0 or "not permitted" in auto.reason
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before


def test_a_control_path_child_runs_under_sched_fifo() -> None:
    if not fifo_permitted():
        pytest.skip("SCHED_FIFO is not permitted here (no CAP_SYS_NICE / RLIMIT_RTPRIO)")
    out = subprocess.run([sys.executable, "-c", PRINT_POLICY], capture_output=True, text=True, timeout=30,
                         preexec_fn=functools.partial(child_setup, 25), check=True)
    assert out.stdout.split() == [str(os.SCHED_FIFO), "25"]
    out = subprocess.run([sys.executable, "-c", PRINT_POLICY], capture_output=True, text=True, timeout=30,
                         preexec_fn=functools.partial(child_setup, 0), check=True)
    assert out.stdout.split() == [str(os.SCHED_OTHER), "0"]


YIELD = ("import os; from mavts_controller.scheduling import yield_one_priority as y; "
         "r = y(); print(r, os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)")


def test_the_mpc_worker_runs_below_the_control_path() -> None:
    """Rate-monotonic: the 10 Hz planner one SCHED_FIFO priority below the 100 Hz feedback path."""
    out = subprocess.run([sys.executable, "-c", YIELD], capture_output=True, text=True, timeout=30, check=True)
    assert out.stdout.split() == ["None", str(os.SCHED_OTHER), "0"]  # not real-time: left alone
    if not fifo_permitted():
        pytest.skip("SCHED_FIFO is not permitted here (no CAP_SYS_NICE / RLIMIT_RTPRIO)")
    for parent, expected in ((25, [str(24), str(os.SCHED_FIFO), "24"]), (1, ["0", str(os.SCHED_OTHER), "0"])):
        out = subprocess.run([sys.executable, "-c", YIELD], capture_output=True, text=True, timeout=30,
                             preexec_fn=functools.partial(child_setup, parent), check=True)
        assert out.stdout.split() == expected, (parent, out.stdout, out.stderr)

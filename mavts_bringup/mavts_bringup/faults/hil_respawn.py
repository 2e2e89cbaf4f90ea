"""Respawn a node that is killed: ``python -m mavts_bringup.faults.hil_respawn STARTS_FILE -- COMMAND...``.

What launch_ros's ``respawn=True`` or a systemd ``Restart=on-failure`` unit does for a node on the vehicle's
computer: run COMMAND, and start it again when it dies of a signal it did not ask for (SIGKILL, SIGSEGV). Each
start appends ``{"pid": ..., "started_s": ...}`` (time.time()) as one JSON line to STARTS_FILE, so a harness
can kill the running instance by pid and see when the next one started. SIGINT and SIGTERM are handed to the
child (SIGINT comes to the whole process group) and end the wrapper with the child's exit code.

A respawn starts one SCHED_FIFO priority below the wrapper's (SCHED_OTHER from priority 1): the first start
comes before the flight, a respawn while the rest of the control path flies at the wrapper's priority, and a
node's start-up is seconds of CPU (imports, the NMPC's set-up). At equal SCHED_FIFO priority that start-up
keeps its core whenever a waking path process needs one, and on two cores the vehicles' failsafe is then
seen late (beyond the row's 0.14 s bound). One below, the running path preempts it (rate-monotonic, as the
NMPC worker yields to the feedback path); the restarted node gives its first setpoints a little later.
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from mavts_controller.scheduling import yield_one_priority

RESPAWN_ON = (-signal.SIGKILL, -signal.SIGSEGV, -signal.SIGABRT)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) < 3 or args[1] != "--":
        print("usage: python -m mavts_bringup.faults.hil_respawn STARTS_FILE -- COMMAND...", file=sys.stderr)
        return 2
    starts, command = Path(args[0]), args[2:]
    stopping = {"signal": None}
    child: subprocess.Popen | None = None

    def forward(signum: int, _frame) -> None:
        stopping["signal"] = signum
        # A group's SIGINT reaches the child by itself (a second one would interrupt its callbacks);
        # a SIGTERM to the wrapper alone (its parent died) must be handed on.
        if signum == signal.SIGTERM and child is not None and child.poll() is None:
            child.send_signal(signum)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, forward)
    starts_so_far = 0
    while True:
        # same process group: the orchestrator's group signals reach it
        child = subprocess.Popen(command, preexec_fn=yield_one_priority if starts_so_far else None)
        starts_so_far += 1
        with open(starts, "a", encoding="utf-8") as stream:
            stream.write(json.dumps({"pid": child.pid, "started_s": time.time()}) + "\n")
        code = child.wait()
        if stopping["signal"] is not None or code not in RESPAWN_ON:
            return code if code >= 0 else 128 - code


if __name__ == "__main__":
    raise SystemExit(main())

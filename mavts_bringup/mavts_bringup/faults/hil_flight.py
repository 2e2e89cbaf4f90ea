"""One HIL flight for the node and link rows: ``scripts/mavts hil`` started, flown to a hover, injected, read.

The flight is the real graph (plant, swarmlink_hil, controller, decision, operator, recorder) on the virtual
bus, or with swarmlink and vehicle_bridge as two processes on another bus (``can``: vcan0, or ``mavts_tcp``
whose hub the orchestrator starts), started by the orchestrator exactly as ``scripts/mavts hil`` does, with a hop scenario whose goal the
operator holds for long (``settle_s`` longer than the row), so the row injects while the load hovers at the
goal. The harness watches ``load/state`` with a client node of its own, injects (signals to the process groups
the orchestrator recorded in ``processes.json``, parameters of the simulated vehicles), then interrupts the
orchestrator, which stops the graph and closes the recording; the row is judged from the bag ``recording/``.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

from mavts_controller.nodes.node_params import CONTROL_QOS
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from mavts_bringup.faults.hil_support import child_env, client_node, executable, spin_until
from mavts_bringup.node_processes import claim_domain_id
from mavts_msgs.msg import LoadState

NAMESPACE = "/mavts"
GOAL_M = (0.5, 0.0, -1.2)
GROUND_Z_M = 0.0
GOAL_TOLERANCE_M = 0.15
SCENARIO = """\
name: {name}
duration_s: 300.0
initial: {{position_m: [0.0, 0.0, {ground}], rotation_vector_rad: [0.2, 0.0, 0.0]}}
goal: {{position_m: [{gx}, {gy}, {gz}], rotation_vector_rad: [0.15, 0.0, 0.0]}}
obstacles:
  - {{center_m: [0.3, 1.2, -0.8], radius_m: 0.3}}
constraints: {{load_tilt_cos: [0.95, 1.0], joint_cos_min: 0.7, angular_rate_max_rad_s: 1.0}}
disturbance: {{vehicle_rad_s2: 0.2, load_m_s2: 0.2, load_rad_s2: 0.2}}
randomize: {{position_m: [0.0, 0.0, 0.0], yaw_rad: 0.0}}
tolerances: {{position_m: {tol}, attitude_rad: 0.1, settle_window_s: 250.0}}
"""
HOVER_TIMEOUT_S = 240.0  # graph start (the first NMPC build compiles; cached afterwards), take-off, flight
STOP_TIMEOUT_S = 90.0


@dataclass
class Flight:
    """A running HIL flight and what the harness saw of it (times: time.time(), as the recording's)."""

    process: subprocess.Popen
    out: Path
    node: Node
    executor: SingleThreadedExecutor
    states: list[tuple[float, LoadState]] = field(default_factory=list)
    marks: dict[str, Any] = field(default_factory=dict)

    def pgid(self, name: str) -> int:
        return int(json.loads((self.out / "processes.json").read_text())[name]["pgid"])

    def signal(self, name: str, sig: int) -> float:
        """Signal the process group of node ``name``; returns the time it was sent."""
        now = time.time()
        os.killpg(self.pgid(name), sig)
        return now

    def spin(self, duration_s: float) -> None:
        deadline = time.monotonic() + duration_s
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
            if self.process.poll() is not None:
                raise RuntimeError(f"the HIL run ended early (exit {self.process.returncode}): "
                                   f"{self.process.stderr.read()[-3000:] if self.process.stderr else ''}")

    def position(self) -> tuple[float, float, float] | None:
        if not self.states:
            return None
        p = self.states[-1][1].pose.position
        return (p.x, p.y, p.z)

    def speed(self) -> float:
        if not self.states:
            return math.inf
        v = self.states[-1][1].linear_velocity
        return math.sqrt(v.x ** 2 + v.y ** 2 + v.z ** 2)

    def wait(self, predicate, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return
            self.spin(0.05)
        raise RuntimeError(f"timed out after {timeout_s:.0f} s waiting for {what}; "
                           f"load at {self.position()}")

    def at_goal(self) -> bool:
        p = self.position()
        return p is not None and math.dist(p, GOAL_M) <= GOAL_TOLERANCE_M and self.speed() < 0.1

    def landed(self) -> bool:
        p = self.position()
        return p is not None and abs(p[2] - GROUND_Z_M) <= 0.05 and self.speed() < 0.05


def respawning_prefix(out: Path, env: dict[str, str], package: str, name: str) -> Path:
    """An ament-like prefix whose ``lib/<package>/<name>`` runs the installed one under :mod:`hil_respawn`."""
    real = executable(package, name, env)
    wrapper = out / "respawn_prefix" / "lib" / package / name
    wrapper.parent.mkdir(parents=True, exist_ok=True)
    wrapper.write_text(f"#!/bin/sh\nexec '{sys.executable}' -m mavts_bringup.faults.hil_respawn "
                       f"'{out / (name + '_starts.jsonl')}' -- '{real}' \"$@\"\n")
    wrapper.chmod(0o755)
    return out / "respawn_prefix"


@contextmanager
def hil_flight(out: Path, seed: int, respawn: tuple[str, str] | None = None, can: str = "virtual") -> Iterator[Flight]:
    """Start the flight, yield once the load hovers at the goal; always stop the graph and close the recording.

    ``respawn`` = (package, executable): that node runs under :mod:`hil_respawn` (restarted when killed).
    ``can``: the ``--can`` of ``scripts/mavts hil`` (anything but ``virtual`` runs swarmlink and vehicle_bridge
    as two processes).
    """
    out.mkdir(parents=True, exist_ok=True)
    scenario = out / "hover.yaml"
    scenario.write_text(SCENARIO.format(name="fault_hover", ground=GROUND_Z_M, gx=GOAL_M[0], gy=GOAL_M[1],
                                        gz=GOAL_M[2], tol=GOAL_TOLERANCE_M))
    domain = claim_domain_id()
    env = child_env(domain)
    if respawn is not None:
        env["AMENT_PREFIX_PATH"] = os.pathsep.join([str(respawning_prefix(out, env, *respawn)),
                                                   env.get("AMENT_PREFIX_PATH", "")])
    run_dir = out / "run"
    command = [sys.executable, "-m", "mavts_bringup.hil_cli", "--scenario", str(scenario), "--takeoff-height", "1.0",
               "--step-timeout", "60", "--seed", str(seed), "--can", can, "--out", str(run_dir), "--no-plots", "--quiet"]
    with open(out / "hil.log", "w", encoding="utf-8") as log:
        process = subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        with client_node("faults_flight", domain) as (node, executor):
            flight = Flight(process, run_dir, node, executor)
            node.create_subscription(LoadState, f"{NAMESPACE}/load/state",
                                     lambda m: flight.states.append((time.time(), m)), CONTROL_QOS)
            flight.wait(flight.at_goal, HOVER_TIMEOUT_S, "the load to hover at the goal")
            flight.spin(2.0)  # settled
            flight.marks["hover_s"] = time.time()
            yield flight
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)  # the orchestrator stops its graph, the recorder last
        try:
            process.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=STOP_TIMEOUT_S)


def read_topics(path: Path, topics: tuple[str, ...], namespace: str = NAMESPACE) -> dict[str, list[tuple[float, Any]]]:
    """(publish time [s, epoch], message) per topic of the recorder's bag directory ``path``, in publish order.

    The publish time is the message's header stamp (the publisher's clock when it published), the receive
    time for types without a header: a recorder that falls behind on a loaded machine does not shift it.
    """
    from mavts_bringup.bag import iter_decoded

    wanted = {f"{namespace}/{t}": t for t in topics}
    rows: dict[str, list[tuple[float, Any]]] = {t: [] for t in topics}
    for topic, _log_ns, publish_ns, decoded in iter_decoded(path, wanted):
        rows[wanted[topic]].append((publish_ns * 1e-9, decoded))
    for values in rows.values():
        values.sort(key=lambda row: row[0])
    return rows


def first_after(rows: list[tuple[float, Any]], after_s: float, predicate) -> float | None:
    """Time of the first row at or after ``after_s`` whose message satisfies ``predicate``."""
    return next((t for t, m in rows if t >= after_s and predicate(m)), None)


def wait_for_client(flight: Flight, client, timeout_s: float = 20.0) -> None:
    if not spin_until(flight.executor, client.service_is_ready, timeout_s):
        raise RuntimeError(f"service {client.srv_name} not available")

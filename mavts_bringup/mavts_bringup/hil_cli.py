"""``scripts/mavts hil``: the whole node graph as a HIL simulation, one process per node.

Starts the graph of :mod:`mavts_bringup.hil_graph` (the ``mavts_tcp`` CAN hub, if
any, and the recorder first, operator last), each node in its own process group
with its log in ``DIR/logs``; the operator node takes off, flies the scenario's goal and lands; then every
process gets SIGINT, stragglers SIGKILL. A node that dies early stops the
run (exit 3, with the tail of its log); Ctrl-C stops it too (exit 130).
This module never imports rclpy: it only orchestrates subprocesses.

Writes ``DIR/recording/`` (all topics, a rosbag2 bag: ``metadata.yaml`` + MCAP), ``DIR/can.log`` (candump, written
by the swarmlink node), PNG plots, and last, atomically, ``DIR/metrics.json``.

Exit status: 0 flown, goal reached, every constraint held; 1 flown but the
operator failed a step or a metric failed; 2 bad input (nothing started);
3 a node crashed; 4 the run exceeded its time limit; 130 interrupted.
"""
from __future__ import annotations

import argparse
import ctypes
import functools
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mavts_bringup.hil_graph import (CAN_LOG_FILE, DEFAULT_CONFIG, DEFAULT_NAMESPACE, DEFAULT_SCENARIO,
                                     DEFAULT_TAKEOFF_HEIGHT_M, HUB_READY_LINE, RECORDING_DIR, GraphSettings, NodeSpec,
                                     build_settings, check_namespace, graph_nodes)
from mavts_bringup.hil_progress import Progress
from mavts_bringup.node_processes import child_environment, claim_domain_id, installed_executable
from mavts_bringup.realtime import DEFAULT_PRIORITY, Scheduling, choose_scheduling, enter_realtime, parse_priority
from mavts_plant.study.atomic_files import write_json_atomic

EXIT_OK, EXIT_FLIGHT_FAILED, EXIT_BAD_INPUT, EXIT_NODE_CRASHED, EXIT_TIMEOUT = 0, 1, 2, 3, 4
EXIT_INTERRUPTED = 130
METRICS_FILE, PROCESSES_FILE = "metrics.json", "processes.json"
POLL_PERIOD_S = 0.2
STOP_GRACE_S = 10.0          # SIGINT -> SIGKILL
RECORDER_READY_TIMEOUT_S = 30.0
# Started and awaited in graph order before the nodes: the CAN hub (mavts_tcp), then the recorder.
READY_LINES = {"bus": HUB_READY_LINE, "recorder": "recorder ready"}
RECORDER_DRAIN_S = 0.5       # let the recorder take the last messages before it stops
LOG_TAIL_LINES = 25
# The operator starts once the recorder records these (so the flight is in the recording).
RECORDED_BEFORE_FLIGHT = ("load/state", "reference", "controller/setpoints", "controller/status",
                          "plant/vehicle_states", "swarmlink/link_health")
# Operator step limits besides the flight (the flight limit is --duration).
GRAPH_TIMEOUT_S = GraphSettings.graph_timeout_s
RUN_MARGIN_S = 30.0
CLOCK_TICKS_PER_S = os.sysconf("SC_CLK_TCK")
PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _die_with_orchestrator() -> None:
    """In the child before exec: SIGTERM it if the orchestrator dies (e.g. SIGKILLed by a wrapper).

    The nodes live in their own sessions, so nothing else would stop them;
    rclpy shuts down cleanly on SIGTERM as on SIGINT.
    """
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass  # not Linux: the normal shutdown path still applies


def child_setup(realtime_priority: int) -> None:
    """``preexec_fn`` of every node: die with the orchestrator; the control path goes real-time."""
    _die_with_orchestrator()
    enter_realtime(realtime_priority)


# ----------------------------------------------------------------------------- processes
def resolve_command(spec: NodeSpec, env: dict[str, str]) -> list[str]:
    """``lib/<package>/<executable>`` over AMENT_PREFIX_PATH, as ``ros2 run`` finds it."""
    return [installed_executable(env, spec.package, spec.executable)]


def process_group_cpu_s() -> dict[int, float]:
    """CPU time [s] (user + system, incl. reaped children) per process group, from /proc/<pid>/stat."""
    totals: dict[int, float] = {}
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/stat", "rb") as stream:
                rest = stream.read().rsplit(b")", 1)[1].split()
        except (OSError, IndexError):
            continue
        pgrp = int(rest[2])
        totals[pgrp] = totals.get(pgrp, 0.0) + sum(int(x) for x in rest[11:15]) / CLOCK_TICKS_PER_S
    return totals


def group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
        return True
    except ProcessLookupError:
        return False
    except PermissionError:
        return True


@dataclass
class Child:
    """A running node process (leader of its own process group)."""

    spec: NodeSpec
    popen: subprocess.Popen
    log_path: Path
    started_s: float
    cpu_s: float = 0.0
    sampled_s: float = 0.0
    exit_code: int | None = None
    stopped_by_us: bool = False

    def log_tail(self, lines: int = LOG_TAIL_LINES) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return "(no log)"

    def log_has(self, text: str) -> bool:
        try:
            return text in self.log_path.read_text(errors="replace")
        except OSError:
            return False


@dataclass
class Graph:
    """The processes of one run and how to stop them."""

    env: dict[str, str]
    logs_dir: Path
    namespace: str
    scheduling: Scheduling = Scheduling(0)
    children: list[Child] = field(default_factory=list)

    def start(self, spec: NodeSpec) -> Child:
        command = resolve_command(spec, self.env) + spec.command_arguments(self.namespace)
        log_path = self.logs_dir / f"{spec.name}.log"
        with open(log_path, "w", encoding="utf-8") as log:
            log.write("$ " + " ".join(command) + "\n")
            log.flush()
            popen = subprocess.Popen(command, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True,
                                     preexec_fn=functools.partial(
                                         child_setup, self.scheduling.for_executable(spec.executable)))
        child = Child(spec, popen, log_path, time.monotonic())
        self.children.append(child)
        return child

    def sample_cpu(self) -> None:
        totals = process_group_cpu_s()
        now = time.monotonic()
        for child in self.children:
            if child.exit_code is None and child.popen.pid in totals:
                child.cpu_s, child.sampled_s = max(child.cpu_s, totals[child.popen.pid]), now

    def poll(self) -> list[Child]:
        """Children that exited since the last poll."""
        ended = []
        for child in self.children:
            if child.exit_code is None and child.popen.poll() is not None:
                child.exit_code = child.popen.returncode
                ended.append(child)
        return ended

    def stop(self, children: list[Child]) -> None:
        """SIGINT to each group, wait up to STOP_GRACE_S, then SIGKILL what is left (groups included)."""
        for child in children:
            if group_alive(child.popen.pid):
                child.stopped_by_us = child.exit_code is None
                _signal_group(child.popen.pid, signal.SIGINT)
        deadline = time.monotonic() + STOP_GRACE_S
        for child in children:
            try:
                child.popen.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for child in children:
            if group_alive(child.popen.pid):
                _signal_group(child.popen.pid, signal.SIGKILL)
            try:
                child.popen.wait(timeout=STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                pass
            if child.exit_code is None:
                child.exit_code = child.popen.returncode

    def stop_all(self) -> None:
        """The nodes first, so the recording sees the graph go down; then the CAN hub; then the recorder."""
        recorders = [c for c in self.children if c.spec.role == "recorder"]
        self.stop([c for c in self.children if c.spec.role not in ("recorder", "bus")])
        self.stop([c for c in self.children if c.spec.role == "bus"])
        if recorders and all(c.exit_code is None for c in recorders):
            time.sleep(RECORDER_DRAIN_S)
        self.stop(recorders)

    def cpu_table(self) -> dict[str, dict[str, float]]:
        return {c.spec.name: {"cpu_s": round(c.cpu_s, 3), "wall_s": round(max(c.sampled_s - c.started_s, 0.0), 3),
                              "cpu_percent": round(100.0 * c.cpu_s / (c.sampled_s - c.started_s), 2)
                              if c.sampled_s > c.started_s else 0.0,
                              "exit_code": c.exit_code}
                for c in self.children}


def _signal_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except ProcessLookupError:
        pass


# ----------------------------------------------------------------------------- run
class Interrupt:
    """SIGINT/SIGTERM of the orchestrator: remembered, handled by the main loop."""

    def __init__(self) -> None:
        self.signal: int | None = None

    def __call__(self, signum: int, _frame: Any) -> None:
        self.signal = signum


def operator_status(child: Child) -> str:
    try:
        with open(child.log_path, "rb") as stream:
            stream.seek(0, os.SEEK_END)
            stream.seek(max(0, stream.tell() - 4096))
            lines = stream.read().decode(errors="replace").splitlines()
    except OSError:
        return ""
    for line in reversed(lines):
        if "status: " in line:
            return line.split("status: ", 1)[1].strip()
    return ""


def failure_lines(child: Child) -> str:
    """The operator's FAILED lines (why the script stopped), else the tail of its log."""
    try:
        lines = [line for line in child.log_path.read_text(errors="replace").splitlines() if "FAILED" in line]
    except OSError:
        lines = []
    return "\n".join(lines) or child.log_tail(8)


@dataclass(frozen=True)
class RunOutcome:
    code: int
    reason: str
    operator_exit_code: int | None


def run_graph(graph: Graph, specs: tuple[NodeSpec, ...], time_limit_s: float, progress: Progress,
              interrupt: Interrupt, processes_path: Path) -> RunOutcome:
    """Start the graph, supervise it until the operator ends, a node dies, the limit passes or a signal."""
    start = time.monotonic()
    recorder: Child | None = None
    for spec in [s for s in specs if s.role in READY_LINES]:
        ready = graph.start(spec)
        if spec.role == "recorder":
            recorder = ready
        while not ready.log_has(READY_LINES[spec.role]):
            if interrupt.signal is not None:
                return RunOutcome(EXIT_INTERRUPTED, f"interrupted by signal {interrupt.signal}", None)
            if graph.poll() or time.monotonic() - start > RECORDER_READY_TIMEOUT_S:
                return RunOutcome(EXIT_NODE_CRASHED, f"{spec.name} did not come up:\n{ready.log_tail()}", None)
            time.sleep(POLL_PERIOD_S)
    for spec in specs:
        if spec.role == "node":
            graph.start(spec)
    write_json_atomic(processes_path, {c.spec.name: {"pid": c.popen.pid, "pgid": c.popen.pid}
                                       for c in graph.children})
    operator_spec = next(s for s in specs if s.role == "operator")
    operator: Child | None = None
    wanted = [f"recording {graph.namespace}/{topic} " for topic in RECORDED_BEFORE_FLIGHT]
    while True:
        graph.sample_cpu()
        if operator is None and (all(recorder.log_has(w) for w in wanted) or
                                 time.monotonic() - start > GRAPH_TIMEOUT_S):
            operator = graph.start(operator_spec)
            write_json_atomic(processes_path, {c.spec.name: {"pid": c.popen.pid, "pgid": c.popen.pid}
                                               for c in graph.children})
            progress.say("graph up: " + ", ".join(f"{c.spec.name} ({c.popen.pid})" for c in graph.children))
        for child in graph.poll():
            if child.spec.role == "operator":
                code = EXIT_OK if child.exit_code == 0 else EXIT_FLIGHT_FAILED
                return RunOutcome(code, "operator finished" if code == EXIT_OK else
                                  f"operator failed (exit {child.exit_code}):\n{failure_lines(child)}", child.exit_code)
            return RunOutcome(EXIT_NODE_CRASHED, f"node '{child.spec.name}' died (exit {child.exit_code}); "
                              f"last lines of {child.log_path}:\n{child.log_tail()}", None)
        if interrupt.signal is not None:
            return RunOutcome(EXIT_INTERRUPTED, f"interrupted by signal {interrupt.signal}", None)
        if time.monotonic() - start > time_limit_s:
            where = (f"operator's last status: {operator_status(operator) or '(none)'}" if operator is not None
                     else "the operator had not started")
            return RunOutcome(EXIT_TIMEOUT, f"run exceeded its time limit of {time_limit_s:.0f} s; {where}", None)
        if operator is not None:
            progress.show(operator_status(operator))
        else:
            missing = [topic for topic, w in zip(RECORDED_BEFORE_FLIGHT, wanted) if not recorder.log_has(w)]
            progress.show(f"waiting for the graph: no {', '.join(missing)} yet" if missing else "graph up")
        time.sleep(POLL_PERIOD_S)


def with_viz(settings: GraphSettings, host: str, port: int) -> GraphSettings:
    """``settings`` with the viz node; ValueError naming the package, or the port and flag, when it cannot serve."""
    import dataclasses

    from mavts_plant.study.viz_sink import VizUnavailable, check_port_free, import_foxglove
    try:
        import_foxglove()
        check_port_free(host, port, "--viz-port")
    except VizUnavailable as error:
        raise ValueError(str(error)) from error
    return dataclasses.replace(settings, viz_port=int(port), viz_host=host)


# ----------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mavts hil", description=__doc__.splitlines()[0].split(": ", 1)[1],
                                     epilog="Exit status: 0 flown and every check passed, 1 flight or metric failed, "
                                            "2 bad input, 3 a node crashed, 4 time limit, 130 interrupted.")
    parser.add_argument("--config", default=DEFAULT_CONFIG, help=f"airframe name or YAML (default {DEFAULT_CONFIG})")
    parser.add_argument("--scenario", default=DEFAULT_SCENARIO,
                        help=f"scenario name or YAML path (default {DEFAULT_SCENARIO})")
    parser.add_argument("--can", default="virtual",
                        help="virtual (default, one process), socketcan:<channel> (e.g. socketcan:vcan0), "
                             "mavts_tcp[:PORT] (a loopback TCP bus whose hub the run starts; port 29536) or any "
                             "python-can <interface>:<channel>; udp_multicast is refused")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="limit for reaching and holding the goal [s] (default: the scenario's duration_s)")
    parser.add_argument("--out", type=Path, default=Path("runs/hil"), metavar="DIR", help="output directory (default runs/hil)")
    parser.add_argument("--namespace", default=DEFAULT_NAMESPACE, help=f"ROS namespace (default {DEFAULT_NAMESPACE})")
    parser.add_argument("--seed", type=int, default=0, help="seed of the scenario draw and the disturbances (>= 0)")
    parser.add_argument("--takeoff-height", type=float, default=DEFAULT_TAKEOFF_HEIGHT_M, metavar="M",
                        help=f"take-off climb [m] (default {DEFAULT_TAKEOFF_HEIGHT_M})")
    parser.add_argument("--step-timeout", type=float, default=GraphSettings.step_timeout_s, metavar="S",
                        help=f"limit of the take-off and of the landing [s] (default {GraphSettings.step_timeout_s:g})")
    parser.add_argument("--raw-frames", action="store_true",
                        help="publish every CAN frame on swarmlink/can_frames (debugging; recorded too, heavy)")
    parser.add_argument("--realtime-priority", default="auto", metavar="auto|off|P",
                        help="SCHED_FIFO priority of the control path (plant, controller, swarmlink); "
                             f"auto (default): {DEFAULT_PRIORITY} if permitted, else the default scheduler")
    parser.add_argument("--viz", action="store_true",
                        help="start the viz node: the run live in Foxglove on ws://127.0.0.1:8765")
    parser.add_argument("--viz-port", type=int, default=8765, metavar="P", help="with --viz: its port (default 8765)")
    parser.add_argument("--viz-host", default="127.0.0.1", metavar="H",
                        help="with --viz: the address it binds (default 127.0.0.1: this machine only)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument("--quiet", action="store_true",
                        help="no progress output (why a run failed is still printed on stderr)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out = args.out.resolve()
    try:
        namespace = check_namespace(args.namespace)
        settings, airframe, realised = build_settings(args.config, args.scenario, args.can, args.seed, out,
                                                      args.takeoff_height, args.duration, args.step_timeout,
                                                      args.raw_frames)
        if out.exists() and not out.is_dir():
            raise ValueError(f"--out {args.out} exists and is not a directory")
        scheduling = choose_scheduling(parse_priority(args.realtime_priority))
        if args.viz:
            settings = with_viz(settings, args.viz_host, args.viz_port)
        if settings.can.interface == "socketcan" and not Path(f"/sys/class/net/{settings.can.channel}").exists():
            raise ValueError(f"--can {args.can}: interface {settings.can.channel} does not exist (create it: "
                             f"sudo ip link add dev {settings.can.channel} type vcan && "
                             f"sudo ip link set up {settings.can.channel})")
    except (ValueError, PermissionError) as error:
        print(f"mavts hil: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT

    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    for stale in (METRICS_FILE, CAN_LOG_FILE, PROCESSES_FILE):
        (out / stale).unlink(missing_ok=True)  # an old result must not survive a new run
    shutil.rmtree(out / RECORDING_DIR, ignore_errors=True)  # nor an old bag (the recorder never overwrites one)
    domain_id = claim_domain_id()
    specs = graph_nodes(settings)
    env = child_environment(domain_id)
    try:
        for spec in specs:
            resolve_command(spec, env)
    except FileNotFoundError as error:
        print(f"mavts hil: error: {error}", file=sys.stderr)
        return EXIT_FLIGHT_FAILED

    progress = Progress(not args.quiet)
    progress.say(f"{args.config} / {realised.scenario.name} (seed {args.seed}) on CAN {settings.can.label}, "
                 f"namespace {namespace}, "
                 f"ROS_DOMAIN_ID {domain_id}; output in {out}")
    progress.say(f"scheduling: {scheduling.describe()}")
    if settings.viz_port is not None:
        progress.say(f"live view: Foxglove -> Open connection -> ws://{settings.viz_host}:{settings.viz_port}")
    interrupt = Interrupt()
    previous = {s: signal.signal(s, interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    graph = Graph(env=env, logs_dir=logs, namespace=namespace, scheduling=scheduling)
    wall_start = time.monotonic()
    try:
        time_limit_s = GRAPH_TIMEOUT_S + 2.0 * settings.step_timeout_s + settings.flight_timeout_s + RUN_MARGIN_S
        outcome = run_graph(graph, specs, time_limit_s, progress, interrupt, out / PROCESSES_FILE)
    finally:
        graph.sample_cpu()
        graph.stop_all()
        for s, handler in previous.items():
            signal.signal(s, handler)
    wall_s = time.monotonic() - wall_start
    if outcome.code == EXIT_OK:
        progress.say(outcome.reason)
    else:
        progress.fail(f"run ended: {outcome.reason}")
    if outcome.code not in (EXIT_OK, EXIT_FLIGHT_FAILED):
        return outcome.code
    return write_results(out, outcome, graph, settings, realised, airframe, domain_id, wall_s, namespace,
                         plots=not args.no_plots, progress=progress)


def write_results(out: Path, outcome: RunOutcome, graph: Graph, settings: GraphSettings, realised: Any,
                  airframe: Any, domain_id: int, wall_s: float, namespace: str, plots: bool,
                  progress: Progress) -> int:
    """Metrics (and plots) from the recording and the CAN log; metrics.json last, atomically."""
    from mavts_bringup.hil_metrics import compute_hil_metrics, format_summary, read_can_log, read_recording, targets_for

    can_log = out / CAN_LOG_FILE
    try:
        series = read_recording(out / RECORDING_DIR, namespace)
        trace = read_can_log(can_log) if can_log.is_file() else None
        targets = targets_for(airframe, realised)
        flight = compute_hil_metrics(series, trace, targets)
    except Exception as error:  # noqa: BLE001 - any unreadable artefact: report it, write no result
        print(f"mavts hil: no metrics: the recording could not be evaluated: {type(error).__name__}: {error} "
              f"(logs in {out / 'logs'})", file=sys.stderr)
        return EXIT_FLIGHT_FAILED
    metrics: dict[str, Any] = {
        "seed": settings.seed, "config": settings.config, "scenario": realised.scenario.name,
        "can": settings.can.label, "domain_id": domain_id, "namespace": namespace,
        "outcome": "completed" if outcome.code == EXIT_OK else "operator_failed",
        "operator_exit_code": outcome.operator_exit_code,
        **flight,
        "initial_position_m": realised.initial_position_m.tolist(),
        "initial_yaw_rad": realised.initial_yaw_rad,
        "disturbance": dict(realised.scenario.disturbance.__dict__),
        "goal_position_m": realised.goal_position_m.tolist(),
        "processes": graph.cpu_table(),
        "scheduling": graph.scheduling.as_dict(),
        "max_node_cpu_percent": max((p["cpu_percent"] for n, p in graph.cpu_table().items()), default=None),
        "wall_time_s": wall_s,
    }
    metrics["real_time_factor"] = 1.0  # the plant runs against the wall clock by construction
    if plots:
        from mavts_bringup.hil_plots import write_hil_figures
        metrics["figures"] = [p.name for p in write_hil_figures(series, targets, out)]
    write_json_atomic(out / METRICS_FILE, metrics)
    if progress.enabled:
        print(format_summary(metrics))
    ok = outcome.code == EXIT_OK and metrics["goal_reached"] and metrics["constraints_fulfilled"]
    return EXIT_OK if ok else EXIT_FLIGHT_FAILED


if __name__ == "__main__":
    raise SystemExit(main())

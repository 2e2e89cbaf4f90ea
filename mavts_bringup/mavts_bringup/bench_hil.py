"""``scripts/mavts bench hil [--json FILE]``: timing of the node graph in a short HIL flight.

Runs ``scripts/mavts hil`` once (its own process, plots off) and reports from
its ``metrics.json``:

* ``setpoint_rate_hz``: TICK frames per second on the bus while airborne (target >= 100);
* ``setpoint_jitter_p99_ms``: p99 of |dt - median dt| between TICK frames (<= 2);
* ``latency_median_ms`` / ``latency_p99_ms``: load-state stamp to the last setpoint
  frame of the tick on the bus (<= 5 / <= 15);
* ``max_node_cpu_percent``: the busiest node's CPU time (utime + stime from
  /proc/<pid>/stat, its whole process group) over its wall time (<= 60).

``--viz`` runs the same flight with the viz node (``hil --viz`` on a free port; its scene goes
to the recorder as ``viz/scene_markers``, no WebSocket client connected), so the control
figures with and without the live view can be set side by side.

``--executor events|single_threaded`` picks the nodes' executor (``MAVTS_EXECUTOR``), and
``--repeat N`` flies N times: the figures are the medians, the JSON keeps every run's value.

The figures depend on the machine's load: this machine has 2 cores shared
with whatever else runs, so run the benchmark alone.
"""
from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from mavts_bringup.hil_graph import DEFAULT_CONFIG, DEFAULT_SCENARIO
from mavts_controller.nodes.executor import DEFAULT_EXECUTOR, EXECUTORS
from mavts_controller.nodes.executor import ENV_VARIABLE as EXECUTOR_VARIABLE

TARGETS = {  # name: (unit, target text, is_met(value))
    "setpoint_rate_hz": ("Hz", ">= 100", lambda v: v >= 100.0 * 0.995),  # 0.5 %: clock-rate rounding
    "setpoint_jitter_p99_ms": ("ms", "<= 2", lambda v: v <= 2.0),
    "latency_median_ms": ("ms", "<= 5", lambda v: v <= 5.0),
    "latency_p99_ms": ("ms", "<= 15", lambda v: v <= 15.0),
    "max_node_cpu_percent": ("%", "<= 60", lambda v: v <= 60.0),
}
EXIT_RUN_FAILED = 1


def figures_from_metrics(metrics: dict[str, Any]) -> dict[str, float | None]:
    """The benchmark's figures out of a HIL ``metrics.json``."""
    return {"setpoint_rate_hz": metrics["setpoints"].get("rate_hz"),
            "setpoint_jitter_p99_ms": metrics["setpoints"].get("jitter_p99_ms"),
            "latency_median_ms": metrics["latency_ms"]["median"],
            "latency_p99_ms": metrics["latency_ms"]["p99"],
            "max_node_cpu_percent": metrics["max_node_cpu_percent"]}


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def run_once(args: argparse.Namespace, out: Path) -> tuple[int, dict[str, Any] | None]:
    """One HIL flight (its own process) into ``out``: its exit code and its metrics (None: none written)."""
    command = [sys.executable, "-m", "mavts_bringup.hil_cli", "--config", args.config, "--scenario",
               args.scenario, "--can", args.can, "--seed", str(args.seed), "--out", str(out), "--no-plots",
               "--quiet", "--realtime-priority", args.realtime_priority]
    if args.duration is not None:
        command += ["--duration", str(args.duration)]
    if args.viz:
        command += ["--viz", "--viz-port", str(free_port())]
    print(f"bench hil: {EXECUTOR_VARIABLE}={args.executor} {' '.join(command[2:])}", flush=True)
    code = subprocess.call(command, env={**os.environ, EXECUTOR_VARIABLE: args.executor})
    metrics_path = out / "metrics.json"
    return code, (json.loads(metrics_path.read_text()) if metrics_path.is_file() else None)


def print_run(metrics: dict[str, Any], figures: dict[str, float | None], code: int, viz: bool) -> None:
    print(f"bench hil ({metrics['config']}, {metrics['scenario']}, CAN {metrics['can']}, run exit {code}, "
          f"seed {metrics['seed']}, viz {'on' if viz else 'off'}):")
    for name, value in figures.items():
        unit, target, met = TARGETS[name]
        shown = "n/a" if value is None else f"{value:9.2f}"
        verdict = "n/a" if value is None else ("ok" if met(value) else "MISSED")
        print(f"  {name:24s} {shown} {unit:3s} target {target:6s} {verdict}")
    for part, row in metrics.get("latency_breakdown_ms", {}).items():
        if row["median"] is not None:
            print(f"    latency {part:13s} median {row['median']:7.2f} ms, p99 {row['p99']:7.2f} ms")
    for node, row in metrics["processes"].items():
        print(f"    cpu {node:16s} {row['cpu_percent']:6.1f} % ({row['cpu_s']:.1f} s over {row['wall_s']:.1f} s)")
    scheduling = metrics.get("scheduling", {})
    print(f"    scheduling: {scheduling.get('policy')} priority {scheduling.get('priority')} "
          f"{scheduling.get('reason') or ''}".rstrip())


def median_figures(runs: list[dict[str, float | None]]) -> dict[str, dict[str, Any]]:
    """Per figure: the median over the runs (``value``), every run's value (``runs``), unit and target."""
    out = {}
    for name, (unit, target, _) in TARGETS.items():
        values = [run[name] for run in runs]
        measured = [v for v in values if v is not None]
        out[name] = {"value": statistics.median(measured) if measured else None, "unit": unit, "target": target}
        if len(runs) > 1:
            out[name]["runs"] = values
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mavts bench hil", description=__doc__.splitlines()[0].split(": ", 1)[1])
    parser.add_argument("--json", type=Path, metavar="FILE", help="write the figures as JSON")
    parser.add_argument("--config", default=DEFAULT_CONFIG)
    parser.add_argument("--scenario", default=DEFAULT_SCENARIO)
    parser.add_argument("--can", default="virtual")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--duration", type=float, default=None, help="flight limit [s] (default: scenario's)")
    parser.add_argument("--out", type=Path, default=None, help="keep the run in DIR (default: a temporary dir)")
    parser.add_argument("--realtime-priority", default="auto", metavar="auto|off|P",
                        help="passed to the HIL run (real-time control path; default auto)")
    parser.add_argument("--viz", action="store_true", help="fly with the viz node (the live view) running")
    parser.add_argument("--executor", choices=EXECUTORS, default=DEFAULT_EXECUTOR,
                        help=f"the nodes' executor ({EXECUTOR_VARIABLE}; default {DEFAULT_EXECUTOR})")
    parser.add_argument("--repeat", type=int, default=1, metavar="N",
                        help="fly N times; the figures are the medians, the JSON keeps every run's")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error(f"--repeat {args.repeat} must be >= 1")

    runs: list[dict[str, float | None]] = []
    codes: list[int] = []
    metrics: dict[str, Any] = {}
    for k in range(args.repeat):
        with tempfile.TemporaryDirectory(prefix="mavts-bench-hil-") as tmp:
            out = args.out / f"run_{k}" if args.out and args.repeat > 1 else (args.out or Path(tmp))
            code, metrics_or_none = run_once(args, out)
            if metrics_or_none is None:
                print(f"bench hil: the HIL run failed (exit {code}) and wrote no metrics; logs in {out / 'logs'}"
                      + ("" if args.out else " (temporary; rerun with --out DIR to keep them)"), file=sys.stderr)
                return EXIT_RUN_FAILED
            metrics = metrics_or_none
        runs.append(figures_from_metrics(metrics))
        codes.append(code)
        print_run(metrics, runs[-1], code, args.viz)
    figures = median_figures(runs)
    if args.repeat > 1:
        print(f"bench hil: medians over {args.repeat} runs (exits {codes}):")
        for name, fig in figures.items():
            shown = "n/a" if fig["value"] is None else f"{fig['value']:9.2f}"
            values = ", ".join("n/a" if v is None else f"{v:.2f}" for v in fig["runs"])
            print(f"  {name:24s} {shown} {fig['unit']:3s} target {fig['target']:6s} runs {values}")
    if args.json is not None:
        payload = {"figures": figures,
                   "seed": metrics["seed"], "config": metrics["config"], "scenario": metrics["scenario"],
                   "can": metrics["can"], "run_exit_code": max(codes), "scheduling": metrics.get("scheduling"),
                   "scheduling_policy": (metrics.get("scheduling") or {}).get("policy"),
                   "viz": args.viz, "executor": args.executor, "runs": args.repeat}
        args.json.write_text(json.dumps(payload, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

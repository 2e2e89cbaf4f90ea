"""``scripts/mavts sim``: one offline closed-loop run, written to ``--out DIR``.

Writes ``DIR/timeseries.npz`` (samples at the control rate), optional PNG figures
(``--plots``) and, last and atomically, ``DIR/metrics.json``. ``--viz`` serves the run live to
Foxglove on ``ws://127.0.0.1:8765`` (``--viz-port``, ``--viz-host``), paced to ``--viz-speed``
times real time (default 1); ``--mcap FILE`` writes the same channels into an MCAP file
(:mod:`mavts_plant.study.viz_sim`). Every input is
validated before DIR is touched: bad input exits with status 2 and a message
naming the field, and leaves no file that could pass for a result.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from mavts_plant.study.atomic_files import write_json_atomic
from mavts_plant.study.controllers import ControllerUnavailable, build_controller, check_start_and_goal
from mavts_plant.study.simulator import CONTROLLERS, SimulationSettings, simulate, stderr_progress

EXIT_BAD_INPUT = 2
EXIT_UNAVAILABLE = 1
METRICS_FILE = "metrics.json"
SERIES_FILE = "timeseries.npz"


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    """Options shared by sim, campaign and compare."""
    parser.add_argument("--config", default="paper_6quad", help="airframe name or YAML path (default paper_6quad)")
    parser.add_argument("--scenario", default="paper", help="scenario name (paper, hover, short) or YAML path")
    parser.add_argument("--no-compile", action="store_true", help="do not compile the plant step with gcc")
    parser.add_argument("--fc-law", choices=("compiled", "core"), default="compiled",
                        help="attitude law inside the plant's FCs (default compiled; core = the Python class)")
    parser.add_argument("--quiet", action="store_true", help="no progress line")


def load_inputs(config: str, scenario: str):
    """(airframe, scenario) or ValueError naming what is wrong."""
    from mavts_controller.airframe import load_airframe

    from mavts_plant.scenario import load_scenario

    airframe = load_airframe(config)
    sc = load_scenario(scenario)
    return airframe, sc


def check_out_dir(out: Path | None) -> None:
    """ValueError when ``--out`` names something that exists and is not a directory."""
    if out is not None and out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a directory")


def input_error(prog: str, error: ValueError | ControllerUnavailable) -> int:
    """Say what is wrong on stderr; the exit status: bad input 2, a controller the core does not provide 1."""
    print(f"{prog}: error: {error}", file=sys.stderr)
    return EXIT_UNAVAILABLE if isinstance(error, ControllerUnavailable) else EXIT_BAD_INPUT


def save_series(path: Path, result) -> None:
    arrays = result.series.as_arrays()
    arrays["seed"] = np.array(result.settings.seed)
    arrays["goal_position_m"] = result.realised.goal_position_m
    arrays["goal_rotation"] = result.realised.goal_rotation
    arrays["obstacle_centres_m"] = result.realised.obstacle_centres_m
    arrays["obstacle_radii_m"] = result.realised.obstacle_radii_m
    tmp = path.with_name(f".{path.name}.tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def write_run(out_dir: Path, result, metrics: dict[str, Any], plots: bool) -> None:
    """One run's files in ``out_dir``: the time series, the figures (with ``plots``) and, last, the metrics."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / METRICS_FILE).unlink(missing_ok=True)  # an old result must not survive a new run
    save_series(out_dir / SERIES_FILE, result)
    if plots:
        from mavts_plant.study.plots import write_figures
        metrics["figures"] = [p.name for p in write_figures(result, out_dir)]
    write_json_atomic(out_dir / METRICS_FILE, metrics)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mavts sim", description=__doc__.splitlines()[0])
    add_common_arguments(parser)
    parser.add_argument("--controller", choices=CONTROLLERS, default="tube_mpc")
    parser.add_argument("--seed", type=int, default=0, help="seed of the start draw and disturbances (>= 0)")
    parser.add_argument("--actuator-tau", type=float, default=None, metavar="T",
                        help="actuator time constant T_a [s] (default: the airframe's, 0.041 s)")
    parser.add_argument("--out", required=True, type=Path, metavar="DIR", help="output directory")
    parser.add_argument("--plots", action="store_true", help="also write PNG figures (Figs. 8-17 style)")
    add_viz_arguments(parser)
    args = parser.parse_args(argv)

    try:
        airframe, scenario = load_inputs(args.config, args.scenario)
        settings = SimulationSettings(controller=args.controller, seed=args.seed,
                                      actuator_time_constant_s=args.actuator_tau,
                                      compile_plant=not args.no_compile, fc_law=args.fc_law)
        realised = scenario.realise(args.seed)
        controller = build_controller(args.controller, airframe, realised)
        check_start_and_goal(controller, realised)
        check_out_dir(args.out)
        viewer = start_viewer(args, airframe, realised, controller)
    except (ValueError, ControllerUnavailable) as exc:
        return input_error("mavts sim", exc)
    if viewer is not None:
        controller = viewer.controller

    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / METRICS_FILE).unlink(missing_ok=True)  # not even a failing run may leave an old result behind
    progress = None if args.quiet else stderr_progress(f"sim {scenario.name}/{args.controller} seed {args.seed}")
    try:
        result = simulate(airframe, scenario, settings, controller=controller, progress=progress)
    finally:
        if viewer is not None:
            viewer.close()
    if progress is not None:
        sys.stderr.write("\n")
    from mavts_plant.study.metrics import compute_metrics
    metrics = compute_metrics(result)
    if viewer is not None:
        metrics["viz"] = viewer.describe()
    write_run(args.out, result, metrics, args.plots)
    print(format_summary(metrics))
    return 0


def add_viz_arguments(parser: argparse.ArgumentParser) -> None:
    """``--viz``, ``--viz-port``, ``--viz-host``, ``--viz-speed`` and ``--mcap``."""
    from mavts_plant.study.viz_sink import DEFAULT_HOST, DEFAULT_PORT
    parser.add_argument("--viz", action="store_true", help="serve the run live to Foxglove (WebSocket)")
    parser.add_argument("--viz-port", type=int, default=DEFAULT_PORT, metavar="P",
                        help=f"port of the live view (default {DEFAULT_PORT})")
    parser.add_argument("--viz-host", default=DEFAULT_HOST, metavar="H",
                        help=f"address the live view binds (default {DEFAULT_HOST}: this machine only)")
    parser.add_argument("--viz-speed", type=float, default=1.0, metavar="X",
                        help="with --viz: simulated time runs at X times real time (default 1)")
    parser.add_argument("--mcap", type=Path, default=None, metavar="FILE",
                        help="write the 3D scene and the plots into an MCAP file Foxglove opens")


class Viewer:
    """The live server and/or MCAP file of one ``sim`` run, and the controller wrapped to feed them."""

    def __init__(self, sink, controller, url: str | None, mcap: Path | None, speed: float | None) -> None:
        self.sink, self.controller, self.url, self.mcap, self.speed = sink, controller, url, mcap, speed

    def close(self) -> None:
        self.sink.close()

    def describe(self) -> dict[str, Any]:
        return {"url": self.url, "mcap": None if self.mcap is None else str(self.mcap), "speed": self.speed,
                "scene_messages": self.controller.streamer.scenes_sent}


def start_viewer(args: argparse.Namespace, airframe, realised, controller) -> Viewer | None:
    """The run's viewer from the ``--viz``/``--mcap`` flags (None without them); ValueError names a bad flag."""
    if not args.viz and args.mcap is None:
        return None
    if args.mcap is not None and (args.mcap.is_dir() or not args.mcap.parent.is_dir()):
        raise ValueError(f"--mcap {args.mcap}: must be a file in an existing directory")
    if not args.viz_speed > 0.0:
        raise ValueError(f"--viz-speed {args.viz_speed} must be > 0")
    from mavts_plant.study.viz_sim import Streamer, ViewedController, run_geometry
    from mavts_plant.study.viz_sink import FoxgloveSink, VizUnavailable
    try:
        sink = FoxgloveSink()
    except VizUnavailable as error:
        raise ValueError(f"--viz/--mcap: {error}") from error
    url = None
    try:
        if args.viz:
            port = sink.serve(args.viz_host, args.viz_port, "--viz-port")
            url = f"ws://{args.viz_host}:{port}"
            print(f"mavts sim: live view on {url} (Foxglove: Open connection -> {url})", flush=True)
        if args.mcap is not None:
            sink.record(str(args.mcap))
    except (VizUnavailable, RuntimeError) as error:
        sink.close()
        raise ValueError(str(error)) from error
    geometry = run_geometry(airframe, realised)
    speed = args.viz_speed if args.viz else None
    viewed = ViewedController(controller, Streamer(geometry, sink), realised, speed)
    return Viewer(sink, viewed, url, args.mcap, speed)


def format_summary(m: dict[str, Any]) -> str:
    cons = " ".join(f"{k}={v['min_margin']:+.3f}{'!' if v['violated'] else ''}" for k, v in m["constraints"].items())
    clear = m["min_obstacle_clearance_m"]
    tube = m["max_tube_excursion_ratio"]
    med = m["mpc"]["median_solve_ms"]
    return (f"{m['scenario']}/{m['controller']} seed {m['seed']} T_a {m['actuator_time_constant_s']:.3f} s: "
            f"stable={m['stable']} final |p-pd|={m['final_position_error_m']:.3f} m "
            f"|log(Rd^T R)|={m['final_attitude_error_rad']:.3f} rad "
            f"clearance={'n/a' if clear is None else f'{clear:.3f}'} m "
            f"tube ratio={'n/a' if tube is None else f'{tube:.2f}'} overshoot={m['position_overshoot_m']:.3f} m\n"
            f"  margins: {cons}\n"
            f"  mpc: {m['mpc']['solves']} solves, {m['mpc']['failures']} failures, {m['mpc']['fallbacks']} fallbacks, "
            f"median {'n/a' if med is None else f'{med:.2f}'} ms; wall {m['wall_time_s']:.1f} s, "
            f"RTF {m['real_time_factor']:.1f}")


if __name__ == "__main__":
    raise SystemExit(main())

"""``scripts/mavts compare``: baseline and tube-MPC on the same scenario and seed, side by side (Section 5.2).

Both runs share the realised start, the obstacle and the disturbance sequence (same
seed, same streams). With ``--out DIR`` each run is written like ``mavts sim``
(``DIR/baseline``, ``DIR/tube_mpc``) and ``DIR/compare.json`` holds both metric sets.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from mavts_plant.study.controllers import ControllerUnavailable, build_controller, check_start_and_goal
from mavts_plant.study.atomic_files import write_json_atomic
from mavts_plant.study.sim_cli import add_common_arguments, check_out_dir, input_error, load_inputs, write_run
from mavts_plant.study.simulator import SimulationSettings, simulate, stderr_progress

CONTROLLER_ORDER = ("baseline", "tube_mpc")
ROWS = (
    ("stable", "stable", "{}"),
    ("constraints fulfilled", "constraints_fulfilled", "{}"),
    ("min obstacle clearance [m]", "min_obstacle_clearance_m", "{:.3f}"),
    ("position overshoot [m]", "position_overshoot_m", "{:.3f}"),
    ("final |p - p_d| [m]", "final_position_error_m", "{:.3f}"),
    ("final |log(R_d^T R0)| [rad]", "final_attitude_error_rad", "{:.3f}"),
    ("max tube excursion ratio", "max_tube_excursion_ratio", "{:.2f}"),
)


def format_side_by_side(metrics: dict[str, dict[str, Any]]) -> str:
    names = [c for c in CONTROLLER_ORDER if c in metrics]
    lines = [f"{'':32}" + "".join(f"{n:>14}" for n in names)]

    def cell(value, fmt):
        return "n/a" if value is None else fmt.format(value)
    for label, key, fmt in ROWS:
        lines.append(f"{label:32}" + "".join(f"{cell(metrics[n].get(key), fmt):>14}" for n in names))
    for cons in ("load_tilt", "joint_range", "thrust", "angular_rate"):
        lines.append(f"{'margin ' + cons:32}" + "".join(
            f"{metrics[n]['constraints'][cons]['min_margin']:>+13.3f}{'!' if metrics[n]['constraints'][cons]['violated'] else ' '}"
            for n in names))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mavts compare", description=__doc__.splitlines()[0])
    add_common_arguments(parser)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--actuator-tau", type=float, default=None, metavar="T")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR")
    parser.add_argument("--plots", action="store_true", help="with --out: PNG figures of both runs")
    args = parser.parse_args(argv)
    try:
        airframe, scenario = load_inputs(args.config, args.scenario)
        realised = scenario.realise(args.seed)
        settings = {c: SimulationSettings(controller=c, seed=args.seed, actuator_time_constant_s=args.actuator_tau,
                                          compile_plant=not args.no_compile, fc_law=args.fc_law)
                    for c in CONTROLLER_ORDER}
        controllers = {c: build_controller(c, airframe, realised) for c in CONTROLLER_ORDER}
        check_start_and_goal(controllers["tube_mpc"], realised)
        check_out_dir(args.out)
    except (ValueError, ControllerUnavailable) as exc:
        return input_error("mavts compare", exc)

    from mavts_plant.study.metrics import compute_metrics
    metrics: dict[str, dict[str, Any]] = {}
    cache: dict = {}
    for c in CONTROLLER_ORDER:
        progress = None if args.quiet else stderr_progress(f"compare {c:8}")
        result = simulate(airframe, scenario, settings[c], controller=controllers[c], progress=progress,
                          plant_cache=cache)
        if progress is not None:
            sys.stderr.write("\n")
        metrics[c] = compute_metrics(result)
        if args.out is not None:
            write_run(args.out / c, result, metrics[c], args.plots)
    print(f"scenario {scenario.name}, seed {args.seed}, T_a {metrics['tube_mpc']['actuator_time_constant_s']} s")
    print(format_side_by_side(metrics))
    if args.out is not None:
        write_json_atomic(args.out / "compare.json", {"seed": args.seed, "scenario": scenario.name,
                                                      "config": args.config, "runs": metrics})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``scripts/mavts campaign``: the paper's Monte-Carlo study (Section 5.1.2), in parallel.

For every actuator time constant T_a, ``--trials`` runs with seeds ``seed_base + j``
(the same seeds for every T_a, so the T_a columns differ only by T_a). Workers are
``multiprocessing`` processes started with ``spawn`` (safe with CasADi and threads);
each keeps its built plant between trials. Per-trial metrics go to
``DIR/trials/*.json``; ``DIR/summary.json`` (rows per T_a) is written last, atomically.

``--sweep START:STOP:STEP`` adds T_a values beyond the list, in increasing order,
and stops at the first T_a at which not every trial is stable (stability first lost).
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from mavts_plant.study.sim_cli import EXIT_BAD_INPUT, add_common_arguments, load_inputs, write_json_atomic

PAPER_ACTUATOR_TAUS_S = (0.021, 0.041, 0.051, 0.061, 0.07)
SUMMARY_FILE = "summary.json"
_WORKER_PLANTS: dict = {}


def parse_taus(text: str) -> list[float]:
    try:
        taus = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--actuator-tau {text!r} must be a comma-separated list of numbers [s]") from None
    if not taus or any(not (0.0 < t <= 1.0) for t in taus):
        raise ValueError(f"--actuator-tau {text!r}: every T_a must be in (0, 1] s")
    return taus


def parse_sweep(text: str) -> list[float]:
    try:
        start, stop, step = (float(x) for x in text.split(":"))
    except ValueError:
        raise ValueError(f"--sweep {text!r} must be START:STOP:STEP [s]") from None
    if not (0.0 < start <= stop <= 1.0 and step > 0.0):
        raise ValueError(f"--sweep {text!r}: need 0 < START <= STOP <= 1 s and STEP > 0")
    return [round(x, 6) for x in np.arange(start, stop + 0.5 * step, step)]


def run_trial(task: tuple[str, str, str, float, int, bool]) -> dict[str, Any]:
    """Worker: one run, returns its metrics (or an ``error`` entry). Top-level, so spawn can pickle it."""
    config, scenario_name, controller, tau, seed, compile_plant = task
    from mavts_plant.study.metrics import compute_metrics
    from mavts_plant.study.simulator import SimulationSettings, simulate

    try:
        airframe, scenario = load_inputs(config, scenario_name)
        settings = SimulationSettings(controller=controller, seed=seed, actuator_time_constant_s=tau,
                                      compile_plant=compile_plant)
        result = simulate(airframe, scenario, settings, plant_cache=_WORKER_PLANTS)
        return compute_metrics(result)
    except Exception as exc:  # a crashing trial is a result (unstable), not the end of the campaign
        return {"seed": seed, "actuator_time_constant_s": tau, "controller": controller, "stable": False,
                "constraints_fulfilled": False, "error": f"{type(exc).__name__}: {exc}"}


def _worst(values: list, fn) -> float | None:
    vals = [v for v in values if v is not None and np.isfinite(v)]
    return float(fn(vals)) if vals else None


def summarise(tau: float, trials: list[dict[str, Any]]) -> dict[str, Any]:
    """One row of ``summary.json`` from the metrics of all trials at ``tau``."""
    ok = [m for m in trials if "error" not in m]
    row = {
        "actuator_time_constant_s": tau,
        "trials": len(trials),
        "stable": int(sum(bool(m.get("stable")) for m in trials)),
        "constraints_fulfilled": int(sum(bool(m.get("constraints_fulfilled")) for m in trials)),
        "stable_and_fulfilled": int(sum(bool(m.get("stable")) and bool(m.get("constraints_fulfilled"))
                                        for m in trials)),
        "errors": int(len(trials) - len(ok)),
        "worst_min_obstacle_clearance_m": _worst([m["min_obstacle_clearance_m"] for m in ok], min),
        "worst_max_tube_excursion_ratio": _worst([m["max_tube_excursion_ratio"] for m in ok], max),
        "worst_final_position_error_m": _worst([m["final_position_error_m"] for m in ok], max),
        "worst_final_attitude_error_rad": _worst([m["final_attitude_error_rad"] for m in ok], max),
        "worst_position_overshoot_m": _worst([m["position_overshoot_m"] for m in ok], max),
        "worst_margins": {name: _worst([m["constraints"][name]["min_margin"] for m in ok], min)
                          for name in ("load_tilt", "joint_range", "thrust", "angular_rate")},
        "mpc_median_solve_ms": _worst([m["mpc"]["median_solve_ms"] for m in ok], np.median),
        "mpc_worst_p99_solve_ms": _worst([m["mpc"]["p99_solve_ms"] for m in ok], max),
        "mpc_worst_max_solve_ms": _worst([m["mpc"]["max_solve_ms"] for m in ok], max),
        "mpc_failures": int(sum(m["mpc"]["failures"] for m in ok)),
        "mpc_fallbacks": int(sum(m["mpc"]["fallbacks"] for m in ok)),
        "unstable_seeds": sorted(int(m["seed"]) for m in trials if not m.get("stable")),
        "attitude_tracking": _worst_tracking(ok),
    }
    return row


def _worst_tracking(trials: list[dict[str, Any]]) -> dict[str, float | None] | None:
    """Worst Lemma 3 figures over the trials (max of each; see ``metrics.attitude_tracking``)."""
    tracked = [m["attitude_tracking"] for m in trials if m.get("attitude_tracking")]
    if not tracked:
        return None
    keys = ("delta_R_p99", "delta_R_max", "force_error_window_max_N", "torque_error_window_max_Nm",
            "delta_R_equivalent_force", "delta_R_equivalent_torque")
    worst = {f"worst_{k}": _worst([t.get(k) for t in tracked], max) for k in keys}
    worst["delta_R_configured"] = tracked[0].get("delta_R_configured")
    return worst


def format_table(rows: list[dict[str, Any]]) -> str:
    def f(x, fmt):
        return "n/a" if x is None else format(x, fmt)
    head = (f"{'T_a [s]':>8} {'trials':>6} {'stable':>6} {'constr.':>7} {'clear. [m]':>10} {'tube':>6} "
            f"{'|p-pd| [m]':>10} {'|e_R| [rad]':>11} {'MPC med/p99/max [ms]':>22} {'Delta_R p99':>11}")
    lines = [head, "-" * len(head)]
    for r in rows:
        mpc = f"{f(r['mpc_median_solve_ms'], '.1f')}/{f(r['mpc_worst_p99_solve_ms'], '.1f')}/" \
              f"{f(r['mpc_worst_max_solve_ms'], '.1f')}"
        lines.append(f"{r['actuator_time_constant_s']:>8.3f} {r['trials']:>6} {r['stable']:>6} "
                     f"{r['constraints_fulfilled']:>7} {f(r['worst_min_obstacle_clearance_m'], '10.3f'):>10} "
                     f"{f(r['worst_max_tube_excursion_ratio'], '6.2f'):>6} "
                     f"{f(r['worst_final_position_error_m'], '10.3f'):>10} "
                     f"{f(r['worst_final_attitude_error_rad'], '11.3f'):>11} {mpc:>22} "
                     f"{f((r.get('attitude_tracking') or {}).get('worst_delta_R_p99'), '11.3f'):>11}")
    return "\n".join(lines)


def _progress(done: int, total: int, t0: float) -> None:
    elapsed = time.perf_counter() - t0
    eta = elapsed / done * (total - done) if done else float("nan")
    bar = "#" * int(30 * done / total)
    sys.stderr.write(f"\rcampaign [{bar:<30}] {done}/{total} trials, {elapsed:6.0f} s elapsed, ETA {eta:5.0f} s")
    sys.stderr.flush()


def run_campaign(config: str, scenario: str, controller: str, taus: list[float], trials: int, workers: int,
                 seed_base: int, compile_plant: bool, out_dir: Path | None, quiet: bool = False,
                 stop_when_unstable: bool = False) -> tuple[list[dict[str, Any]], dict[float, list[dict]]]:
    """Run all trials; returns (rows, metrics by T_a). ``stop_when_unstable`` implements the sweep."""
    ctx = mp.get_context("spawn")
    rows: list[dict[str, Any]] = []
    by_tau: dict[float, list[dict]] = {}
    total = trials * len(taus)
    done, t0 = 0, time.perf_counter()
    with ctx.Pool(processes=workers) as pool:
        for tau in taus:
            tasks = [(config, scenario, controller, tau, seed_base + j, compile_plant) for j in range(trials)]
            results = []
            for m in pool.imap_unordered(run_trial, tasks):
                results.append(m)
                done += 1
                if out_dir is not None:
                    write_json_atomic(out_dir / "trials" / f"Ta_{tau:.3f}_seed_{int(m['seed']):05d}.json", m)
                if not quiet:
                    _progress(done, total, t0)
            results.sort(key=lambda m: m["seed"])
            by_tau[tau] = results
            rows.append(summarise(tau, results))
            if stop_when_unstable and rows[-1]["stable"] < trials:
                break
    if not quiet:
        sys.stderr.write("\n")
    return rows, by_tau


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mavts campaign", description=__doc__.splitlines()[0])
    add_common_arguments(parser)
    parser.add_argument("--controller", choices=("tube_mpc", "baseline"), default="tube_mpc")
    parser.add_argument("--trials", type=int, default=50, help="trials per T_a (paper: 50)")
    parser.add_argument("--actuator-tau", default=",".join(str(t) for t in PAPER_ACTUATOR_TAUS_S),
                        help="comma-separated T_a values [s] (paper: 0.021,0.041,0.051,0.061,0.07)")
    parser.add_argument("--sweep", default=None, metavar="START:STOP:STEP",
                        help="after the list, increase T_a until stability is first lost")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--seed-base", type=int, default=0, help="trial j uses seed seed_base + j")
    parser.add_argument("--out", required=True, type=Path, metavar="DIR")
    args = parser.parse_args(argv)
    try:
        if args.trials < 1:
            raise ValueError(f"--trials = {args.trials} must be >= 1")
        if args.workers < 1:
            raise ValueError(f"--workers = {args.workers} must be >= 1")
        if args.seed_base < 0:
            raise ValueError(f"--seed-base = {args.seed_base} must be >= 0")
        taus = parse_taus(args.actuator_tau)
        sweep = parse_sweep(args.sweep) if args.sweep else []
        _airframe, scenario = load_inputs(args.config, args.scenario)
        for j in range(args.trials):  # every start must be admissible before anything runs
            scenario.realise(args.seed_base + j)
        if args.out.exists() and not args.out.is_dir():
            raise ValueError(f"--out {args.out} exists and is not a directory")
    except ValueError as exc:
        print(f"mavts campaign: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT

    (args.out / "trials").mkdir(parents=True, exist_ok=True)
    (args.out / SUMMARY_FILE).unlink(missing_ok=True)
    wall0 = time.perf_counter()
    compile_plant = not args.no_compile
    if compile_plant:
        _warm_plant_cache(args.config, args.scenario, taus + sweep)
    rows, _ = run_campaign(args.config, args.scenario, args.controller, taus, args.trials, args.workers,
                           args.seed_base, compile_plant, args.out, args.quiet)
    sweep_rows: list[dict] = []
    first_unstable = next((r["actuator_time_constant_s"] for r in rows if r["stable"] < r["trials"]), None)
    if sweep and first_unstable is None:
        extra = [t for t in sweep if t > max(taus)]
        sweep_rows, _ = run_campaign(args.config, args.scenario, args.controller, extra, args.trials, args.workers,
                                     args.seed_base, compile_plant, args.out, args.quiet, stop_when_unstable=True)
        first_unstable = next((r["actuator_time_constant_s"] for r in sweep_rows if r["stable"] < r["trials"]), None)
    summary = {"config": args.config, "scenario": args.scenario, "controller": args.controller,
               "trials_per_tau": args.trials, "seeds": [args.seed_base, args.seed_base + args.trials - 1],
               "workers": args.workers, "rows": rows, "sweep_rows": sweep_rows,
               "first_unstable_actuator_time_constant_s": first_unstable,
               "paper_first_unstable_actuator_time_constant_s": "> 0.07",
               "wall_time_s": time.perf_counter() - wall0}
    write_json_atomic(args.out / SUMMARY_FILE, summary)
    print(format_table(rows + sweep_rows))
    print(f"stability first lost at T_a = {first_unstable} s (paper: above 0.07 s); "
          f"wall time {summary['wall_time_s']:.0f} s")
    return 0


def _warm_plant_cache(config: str, scenario_name: str, taus: list[float]) -> None:
    """Compile the plant library once in the parent, so workers only load the cached .so.

    T_a is an input of the compiled Function, so one build serves every T_a; doing it here
    keeps N workers from compiling the same library at the same time.
    """
    from mavts_plant.study.simulator import SimulationSettings, build_plant

    airframe, scenario = load_inputs(config, scenario_name)
    build_plant(airframe, scenario, SimulationSettings(actuator_time_constant_s=taus[0], compile_plant=True))


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark of the NMPC and the feedback path: ``scripts/mavts bench mpc [--json FILE]``.

Runs Algorithm 1 (``TubeMpcController``) closed loop on the paper scenario
(``nominal_sim.paper_scenario``, load-only model with U(−1, 1) disturbances,
feedback at 100 Hz) for ``--steps`` MPC samples and reports:

* ``mpc_solve_median_ms``, ``mpc_solve_p99_ms``, ``mpc_solve_max_ms``: the
  NMPC's numerical solve at N = 7 (warm-started real-time iterations; the
  cold first solve is excluded and printed separately);
* ``mpc_n20_solve_median_ms``: the same at N = 20;
* the converged SQP (``mpc.configure.CONVERGED_OPTIONS``: until ‖Δw‖∞ ≤
  1e-3) closed loop on the same scenario and seed: ``mpc_converged_solve_median_ms``,
  ``mpc_converged_solve_p99_ms``, ``mpc_converged_iterations_median`` and
  ``mpc_sqp_iteration_median_ms`` (solve time / iterations, median over its
  samples); in that run IPOPT solves every sample's problem too (same
  arguments, timed on their own, its answers unused):
  ``mpc_ipopt_solve_median_ms``; the extras give the ratio, the fraction of
  samples that converged and the largest first-wrench difference to IPOPT;
* ``feedback_allocation_median_ms``: per feedback call for six vehicles, the
  ancillary law (32)-(34) (with the nominal point, one compiled call:
  ``algorithm.nominal_feedback_function``) + the allocation
  (the controller's ``Allocator``) + the commands (45)-(46)
  (``allocation.vehicle_commands``), timed inside the closed loop;
  ``controller_feedback_call_median_ms`` (extra) is the whole
  ``TubeMpcController.feedback()`` call, which adds the nominal point
  between samples and the diagnostics.

Wall times include waiting for the CPU when other processes load the machine;
the extras ``*_cpu_*`` give the solving thread's CPU time and
``load_average_1min_before`` the load, so a run on a busy machine can be
read. Each figure is printed next to its target; ``--json FILE`` writes
``{"figures": {name: {"value", "unit", "target"}}, "seed": ..., ...}``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from mavts_controller import algorithm_output
from mavts_controller.airframe import load_airframe
from mavts_controller.algorithm import TubeMpcController
from mavts_controller.mpc.configure import CONVERGED_OPTIONS, mpc_config
from mavts_controller.mpc.types import Obstacle
from mavts_controller.nominal_sim import NominalSimSettings, paper_scenario, run_closed_loop

TARGETS = {
    "mpc_solve_median_ms": ("ms", "<= 2"),
    "mpc_solve_p99_ms": ("ms", "<= 10"),
    "mpc_solve_max_ms": ("ms", "report"),
    "mpc_n20_solve_median_ms": ("ms", "<= 1.5"),
    "feedback_allocation_median_ms": ("ms", "<= 0.2"),
    "mpc_sqp_iteration_median_ms": ("ms", "<= 0.5"),
    "mpc_converged_solve_median_ms": ("ms", "<= 2"),
    "mpc_converged_solve_p99_ms": ("ms", "<= 5"),
    "mpc_converged_iterations_median": ("-", "report"),
    "mpc_ipopt_solve_median_ms": ("ms", "report (converged SQP / IPOPT is the headline)"),
}
FEEDBACK_STEP_S = 0.01
"""Feedback period of the benchmark run [s] (100 Hz)."""


def _controller(config_name: str, seed: int, horizon_steps: int,
                **options: object) -> tuple[TubeMpcController, object]:
    airframe = load_airframe(config_name)
    scenario = paper_scenario(seed)
    # no time budget: the benchmark measures solves, it must not replace slow ones
    config = replace(mpc_config(airframe, time_budget_s=math.inf, **options), horizon_steps=horizon_steps)
    ctrl = TubeMpcController(airframe, [Obstacle(scenario.obstacle_centre_m,
                                                 scenario.obstacle_radius_m)], config)
    return ctrl, scenario


class _Timed:
    """Wraps a function and adds its wall time to a shared per-call counter."""

    def __init__(self, fn: Callable, counter: list[float]) -> None:
        self.fn, self.counter = fn, counter

    def __call__(self, *args: object, **kwargs: object) -> object:
        start = time.perf_counter()
        out = self.fn(*args, **kwargs)
        self.counter[-1] += time.perf_counter() - start
        return out


def _timed_run(ctrl: TubeMpcController, scenario: object, duration: float,
               settings: NominalSimSettings) -> tuple[object, np.ndarray]:
    """Closed-loop run with the feedback-law + allocation time recorded per call."""
    counter: list[float] = [0.0]
    originals = (ctrl.allocator.allocate, algorithm_output.vehicle_commands)
    law = ctrl._feedback_law  # the nominal point and the ancillary law, one call
    ctrl._feedback_law = _Timed(law, counter)  # type: ignore[assignment]
    ctrl.allocator.allocate = _Timed(originals[0], counter)  # type: ignore[method-assign]
    algorithm_output.vehicle_commands = _Timed(originals[1], counter)  # type: ignore[assignment]
    feedback = ctrl.feedback

    def counted_feedback(*args: object) -> object:
        out = feedback(*args)  # type: ignore[arg-type]
        counter.append(0.0)
        return out

    ctrl.feedback = counted_feedback  # type: ignore[method-assign]
    try:
        log = run_closed_loop(ctrl, scenario, duration, settings)  # type: ignore[arg-type]
    finally:
        del ctrl.allocator.allocate
        algorithm_output.vehicle_commands = originals[1]
        ctrl._feedback_law = law  # type: ignore[assignment]
        del ctrl.feedback
    return log, np.array(counter[:-1])


def _cpu_times_ms(ctrl: TubeMpcController) -> list[float]:
    """Wrap ``ctrl.mpc.solve`` to collect each solve's thread CPU time [ms]."""
    cpu: list[float] = []
    solve = ctrl.mpc.solve

    def recording(*args: object) -> object:
        sol = solve(*args)  # type: ignore[arg-type]
        cpu.append(1e3 * sol.extra["solve_cpu_time_s"])
        return sol

    ctrl.mpc.solve = recording  # type: ignore[method-assign]
    return cpu


class _Shadow:
    """The NMPC's back end, whose every problem a second back end (IPOPT) also solves, timed apart.

    The loop goes on with the first back end's answers; both solve times [ms, wall] and the
    first-wrench difference are recorded per sample (the NMPC's own ``solve_time_s`` would
    include the shadow's).
    """

    def __init__(self, backend: object, shadow: object, wrench: slice) -> None:
        self.backend, self.shadow, self.wrench = backend, shadow, wrench
        self.own_ms: list[float] = []
        self.own_cpu_ms: list[float] = []
        self.wall_ms: list[float] = []
        self.cpu_ms: list[float] = []
        self.iterations: list[int] = []
        self.wrench_difference: list[float] = []
        self.converged: list[bool] = []

    def __getattr__(self, name: str) -> object:
        return getattr(self.backend, name)

    def solve(self, *args: object) -> object:
        start, start_cpu = time.perf_counter(), time.thread_time()
        result = self.backend.solve(*args)  # type: ignore[attr-defined]
        self.own_ms.append(1e3 * (time.perf_counter() - start))
        self.own_cpu_ms.append(1e3 * (time.thread_time() - start_cpu))
        self.iterations.append(int(result.iterations))
        start, start_cpu = time.perf_counter(), time.thread_time()
        other = self.shadow.solve(*args)  # type: ignore[attr-defined]
        self.wall_ms.append(1e3 * (time.perf_counter() - start))
        self.cpu_ms.append(1e3 * (time.thread_time() - start_cpu))
        self.converged.append(bool(result.converged))
        self.wrench_difference.append(float(np.max(np.abs(result.w[self.wrench] - other.w[self.wrench]))))
        return result


def _converged_run(config_name: str, seed: int, steps: int, settings: NominalSimSettings) -> tuple[dict, dict]:
    """The converged SQP closed loop with IPOPT shadowing it: (figures, extras)."""
    ctrl, scenario = _controller(config_name, seed, 7, **CONVERGED_OPTIONS)
    ipopt, _ = _controller(config_name, seed, 7, solver="ipopt")
    first_wrench = ctrl.mpc.layout.u_index(0)
    shadow = _Shadow(ctrl.mpc.backend, ipopt.mpc.backend, slice(first_wrench.start, first_wrench.start + 6))
    ctrl.mpc.backend = shadow  # type: ignore[assignment]
    log = run_closed_loop(ctrl, scenario, steps * 0.1, settings)
    solves_ms = np.array(shadow.own_ms[1:])  # warm solves: the cold first one is excluded
    warm_iterations = np.array(shadow.iterations[1:], dtype=float)
    ipopt_ms = np.array(shadow.wall_ms[1:])
    figures = {
        "mpc_sqp_iteration_median_ms": float(np.median(solves_ms / warm_iterations)),
        "mpc_converged_solve_median_ms": float(np.median(solves_ms)),
        "mpc_converged_solve_p99_ms": float(np.percentile(solves_ms, 99)),
        "mpc_converged_iterations_median": float(np.median(warm_iterations)),
        "mpc_ipopt_solve_median_ms": float(np.median(ipopt_ms)),
    }
    converged = np.array(shadow.converged[1:])
    own_cpu_ms = np.array(shadow.own_cpu_ms[1:])
    extra = {"converged_solve_cpu_median_ms": float(np.median(own_cpu_ms)),
             "converged_solve_cpu_p99_ms": float(np.percentile(own_cpu_ms, 99)),
             "sqp_iteration_cpu_median_ms": float(np.median(own_cpu_ms / warm_iterations)),
             "ipopt_solve_cpu_median_ms": float(np.median(shadow.cpu_ms[1:])),"ipopt_over_converged_sqp_median": float(np.median(ipopt_ms) / np.median(solves_ms)),
             "converged_fraction": float(np.mean(converged)),
             "converged_first_wrench_vs_ipopt_max": float(np.max(np.array(shadow.wrench_difference[1:])[converged]))
             if converged.any() else float("nan"),
             "converged_final_position_error_m": log.final_position_error_m,
             "converged_final_angle_rad": log.final_angle_rad,
             "converged_fallbacks": int(sum(f != "none" for f in log.fallback[::10]))}
    return figures, extra


def run(config_name: str, seed: int, steps: int, with_n20: bool) -> dict:
    """Run the benchmark; returns the JSON document."""
    duration = steps * 0.1
    load_before = os.getloadavg()[0]
    ctrl, scenario = _controller(config_name, seed, 7)
    cpu7 = _cpu_times_ms(ctrl)
    settings = NominalSimSettings(step_s=FEEDBACK_STEP_S, seed=seed)
    log, core_s = _timed_run(ctrl, scenario, duration, settings)
    solves_ms = log.mpc_solve_time_s[1:] * 1e3
    figures = {
        "mpc_solve_median_ms": float(np.median(solves_ms)),
        "mpc_solve_p99_ms": float(np.percentile(solves_ms, 99)),
        "mpc_solve_max_ms": float(np.max(solves_ms)),
        "feedback_allocation_median_ms": float(np.median(core_s) * 1e3),
    }
    extra = {"cold_solve_ms": float(log.mpc_solve_time_s[0] * 1e3),
             "mpc_solve_cpu_median_ms": float(np.median(cpu7[1:])),
             "mpc_solve_cpu_p99_ms": float(np.percentile(cpu7[1:], 99)),
             "load_average_1min_before": float(load_before),
             "feedback_allocation_p99_ms": float(np.percentile(core_s, 99) * 1e3),
             "controller_feedback_call_median_ms": float(np.median(log.feedback_time_s) * 1e3),
             "build_s": float(ctrl.mpc.build_seconds),
             "compiled": bool(getattr(ctrl.mpc.backend, "compiled", False)),
             "final_position_error_m": log.final_position_error_m,
             "final_angle_rad": log.final_angle_rad,
             "fallbacks": int(sum(f != "none" for f in log.fallback[::10])),
             "mpc_samples": int(solves_ms.size + 1)}
    converged_figures, converged_extra = _converged_run(config_name, seed, steps, settings)
    figures.update(converged_figures)
    extra.update(converged_extra)
    if with_n20:
        ctrl20, scenario20 = _controller(config_name, seed, 20)
        cpu20 = _cpu_times_ms(ctrl20)
        log20 = run_closed_loop(ctrl20, scenario20, duration, settings)
        extra["n20_solve_cpu_median_ms"] = float(np.median(cpu20[1:]))
        figures["mpc_n20_solve_median_ms"] = float(np.median(log20.mpc_solve_time_s[1:]) * 1e3)
        extra["n20_solve_p99_ms"] = float(np.percentile(log20.mpc_solve_time_s[1:], 99) * 1e3)
        extra["n20_build_s"] = float(ctrl20.mpc.build_seconds)
    doc = {"figures": {name: {"value": value, "unit": TARGETS[name][0],
                              "target": TARGETS[name][1]} for name, value in figures.items()},
           "seed": seed, "config": config_name, "steps": steps,
           "solver": ctrl.mpc.config.solver, "extra": extra}
    return doc


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point (see module docstring)."""
    parser = argparse.ArgumentParser(prog="mavts bench mpc", description=__doc__.splitlines()[0])
    parser.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    parser.add_argument("--config", default="paper_6quad", help="airframe name or YAML path")
    parser.add_argument("--seed", type=int, default=1, help="scenario and disturbance seed")
    parser.add_argument("--steps", type=int, default=150, help="closed-loop MPC samples")
    parser.add_argument("--skip-n20", action="store_true", help="skip the N = 20 run")
    args = parser.parse_args(argv)
    if args.steps < 2:
        parser.error(f"--steps must be >= 2, got {args.steps}")
    start = time.perf_counter()
    doc = run(args.config, args.seed, args.steps, not args.skip_n20)
    for name, fig in doc["figures"].items():
        print(f"{name:32s} {fig['value']:10.3f} {fig['unit']:3s}  target {fig['target']}")
    for name, value in doc["extra"].items():
        print(f"  {name}: {value}")
    print(f"  seed {doc['seed']}, {args.steps} MPC samples, solver {doc['solver']}, "
          f"wall {time.perf_counter() - start:.1f} s")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(doc, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``scripts/mavts bench sim``: speed of the plant and of the offline closed loop.

Figures (printed next to their targets; ``--json FILE`` writes
``{"figures": {name: {"value", "unit", "target"}}}``):

* ``plant_real_time_factor``: plant + six FCs + rotors + actuators alone (held hover
  commands), 1 ms step, paper airframe; simulated / wall time on one core.
* ``plant_step_us``: wall time per 1 ms plant step (all vehicles and inner loops).
* ``sim_real_time_factor``: the paper scenario closed loop (controller at 100 Hz, MPC
  at 0.1 s, plant at 1 ms), one trial, one core.
* ``campaign_250_trials_estimate_s``: 250 x the measured wall time per 20 s of simulated
  time (the paper's trial length) / 2 workers (perfect scaling on 2 cores assumed; the
  campaign's own wall time is in its summary).
* ``sim_mpc_median_solve_ms``: median NMPC solve time in that run (informative).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

CAMPAIGN_TRIALS = 250
CAMPAIGN_WORKERS = 2
TARGET_RTF = 20.0
"""Real-time factor the plant alone must reach."""
TARGET_SIM_RTF = 50.0
"""Real-time factor of the closed loop (controller, NMPC and plant) on the paper scenario."""
TARGET_CAMPAIGN_S = 600.0
PLANT_BENCH_SIM_S = 20.0
PAPER_TRIAL_DURATION_S = 20.0


def bench_plant(config: str, compile_plant: bool) -> tuple[float, float]:
    """(real-time factor, us per plant step) of the plant with hover commands and disturbances."""
    from mavts_controller.airframe import load_airframe
    from mavts_controller.state import VehicleCommand

    from mavts_plant.disturbance import DisturbanceBounds, DisturbanceGenerator
    from mavts_plant.plant import (Plant, PlantConfig, commands_to_vector, plant_model_from_airframe,
                                   rotor_params_from_airframe)

    airframe = load_airframe(config)
    model = plant_model_from_airframe(airframe)
    plant = Plant(model, PlantConfig(rotor=rotor_params_from_airframe(airframe), compile=compile_plant))
    n = model.n
    T = model.rigid_body.m_t_kg * airframe.gravity_m_s2 / n
    plant.reset(np.zeros(3), np.eye(3), np.zeros(3), np.zeros(3), [np.eye(3)] * n, np.full(n, T))
    cmd = commands_to_vector([VehicleCommand(np.eye(3), np.zeros(3), T)] * n)
    gen = DisturbanceGenerator(DisturbanceBounds(), n, seed=0)
    periods = int(round(PLANT_BENCH_SIM_S / plant.config.control_period_s))
    t0 = time.perf_counter()
    for _ in range(periods):
        plant.advance(cmd, gen.at(plant.t_s))
    wall = time.perf_counter() - t0
    steps = periods * plant.config.control_period_s / plant.config.step_s
    return PLANT_BENCH_SIM_S / wall, wall / steps * 1e6


def bench_closed_loop(config: str, scenario: str, controller: str, seed: int, compile_plant: bool,
                      actuator_tau: float | None) -> dict:
    from mavts_plant.study.metrics import compute_metrics
    from mavts_plant.study.sim_cli import load_inputs
    from mavts_plant.study.simulator import SimulationSettings, simulate

    airframe, sc = load_inputs(config, scenario)
    result = simulate(airframe, sc, SimulationSettings(controller=controller, seed=seed, compile_plant=compile_plant,
                                                       actuator_time_constant_s=actuator_tau))
    return compute_metrics(result)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mavts bench sim", description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="paper_6quad")
    parser.add_argument("--scenario", default="paper")
    parser.add_argument("--controller", choices=("tube_mpc", "baseline"), default="tube_mpc")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--actuator-tau", type=float, default=None, metavar="T")
    parser.add_argument("--no-compile", action="store_true")
    parser.add_argument("--plant-only", action="store_true", help="skip the closed-loop run")
    parser.add_argument("--json", type=Path, default=None, metavar="FILE")
    args = parser.parse_args(argv)
    try:
        from mavts_plant.study.sim_cli import load_inputs
        load_inputs(args.config, args.scenario)
    except ValueError as exc:
        print(f"mavts bench sim: error: {exc}", file=sys.stderr)
        return 2

    figures: dict[str, dict] = {}
    rtf, step_us = bench_plant(args.config, not args.no_compile)
    figures["plant_real_time_factor"] = {"value": rtf, "unit": "-", "target": f">= {TARGET_RTF:g}"}
    figures["plant_step_us"] = {"value": step_us, "unit": "us", "target": "<= 50 (RTF 20)"}
    if not args.plant_only:
        m = bench_closed_loop(args.config, args.scenario, args.controller, args.seed, not args.no_compile,
                              args.actuator_tau)
        if m["simulated_s"] <= 0.0:
            print(f"mavts bench sim: the closed loop did not run: {m['divergence_reason']}", file=sys.stderr)
            return 1
        # A trial of the paper's campaign lasts 20 s; scale this run's wall time to it.
        trial_s = float(m["wall_time_s"]) * PAPER_TRIAL_DURATION_S / m["simulated_s"]
        figures["sim_real_time_factor"] = {"value": float(m["real_time_factor"]), "unit": "-",
                                           "target": f">= {TARGET_SIM_RTF:g} ({args.controller}, {args.scenario})"}
        figures["trial_20s_wall_time_s"] = {"value": trial_s, "unit": "s",
                                        "target": f"<= {TARGET_CAMPAIGN_S * CAMPAIGN_WORKERS / CAMPAIGN_TRIALS:.1f}"}
        figures["campaign_250_trials_estimate_s"] = {
            "value": trial_s * CAMPAIGN_TRIALS / CAMPAIGN_WORKERS, "unit": "s",
            "target": f"<= {TARGET_CAMPAIGN_S:g} (2 workers)"}
        if m["mpc"]["median_solve_ms"] is not None:
            figures["sim_mpc_median_solve_ms"] = {"value": float(m["mpc"]["median_solve_ms"]), "unit": "ms",
                                                  "target": "(informative)"}
    for name, f in figures.items():
        print(f"{name:34} {f['value']:12.3f} {f['unit']:>3}   target {f['target']}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"figures": figures}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

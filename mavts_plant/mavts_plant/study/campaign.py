"""``scripts/mavts campaign``: the paper's Monte-Carlo study (Section 5.1.2) and sweeps, on Dask distributed.

For every actuator time constant T_a and every combination of ``--set NAME=v1,v2,...``
values, ``--trials`` runs with seeds ``seed_base + j`` (the same seeds everywhere, so the
rows differ only by what is swept). The trials run on a Dask ``LocalCluster`` of
``--workers`` processes, or on an existing cluster (``--scheduler tcp://HOST:PORT``).
Each finished trial is written at once, atomically, to ``DIR/trials/<trial id>.json``; a
re-run with the same arguments skips those and runs the rest (the arguments are pinned in
``DIR/campaign.json``; other arguments into the same DIR are refused). Last come
``DIR/trials.parquet`` (a row per trial, every scalar metric) and ``DIR/summary.json``
(a row per T_a and swept values; ``complete`` false and the count of missing trials after
Ctrl-C, exit 130).

``--sweep START:STOP:STEP`` adds T_a values beyond the list, in increasing order, and
stops at the first T_a at which not every trial is stable (stability first lost).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from mavts_plant.study import campaign_cluster as cc
from mavts_plant.study import campaign_spec as spec
from mavts_plant.study.atomic_files import write_json_atomic
from mavts_plant.study.campaign_progress import Progress
from mavts_plant.study.campaign_results import TRIALS_TABLE, flatten, format_table, summarise, write_trials_table
from mavts_plant.study.campaign_worker import TrialTask
from mavts_plant.study.controllers import ControllerUnavailable
from mavts_plant.study.sim_cli import add_common_arguments, input_error

PAPER_ACTUATOR_TAUS_S = (0.021, 0.041, 0.051, 0.061, 0.07)
SUMMARY_FILE = "summary.json"
EXIT_CLUSTER = 1
EXIT_INTERRUPTED = 130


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


class Campaign:
    """The planned trials of one campaign in ``out_dir`` and the ones finished so far."""

    def __init__(self, args: argparse.Namespace, combos: list[spec.Combination], sweeps: list[spec.Sweep]) -> None:
        self.args, self.combos, self.sweeps = args, combos, sweeps
        self.trials_dir = args.out / "trials"
        self.done: dict[str, dict[str, Any]] = {}
        self.planned: list[spec.Trial] = []

    def trials_at(self, tau: float) -> list[spec.Trial]:
        return [spec.Trial(tau, combo, self.args.seed_base + j) for combo in self.combos
                for j in range(self.args.trials)]

    def load_done(self) -> None:
        """The trials already written by an earlier run of this campaign."""
        for path in self.trials_dir.glob("*.json"):
            record = json.loads(path.read_text())
            self.done[record["trial_id"]] = record

    def task(self, trial: spec.Trial) -> TrialTask:
        combo, a = trial.combination, self.args
        return TrialTask(trial.trial_id, a.config, a.scenario, combo.airframe_data, combo.scenario_data,
                         (spec.document_digest(combo.airframe_data), spec.document_digest(combo.scenario_data)),
                         a.controller, trial.actuator_time_constant_s, trial.seed, not a.no_compile, a.fc_law,
                         str(a.mcap_failures.resolve()) if a.mcap_failures else "")

    def run(self, client: Any, tau_values: list[float], progress: Progress) -> None:
        """Run the missing trials at these T_a values; each is written the moment it arrives."""
        trials = [t for tau in tau_values for t in self.trials_at(tau)]
        self.planned += trials
        todo = [self.task(t) for t in trials if t.trial_id not in self.done]
        progress.plan(len(trials), [self.done[t.trial_id]["metrics"] for t in trials if t.trial_id in self.done])
        by_id = {t.trial_id: t for t in trials}

        def record(task: TrialTask, result: dict[str, Any]) -> None:
            trial = by_id[task.trial_id]
            entry = {"trial_id": task.trial_id, "set": dict(trial.combination.values), **result}
            write_json_atomic(self.trials_dir / f"{task.trial_id}.json", entry)
            self.done[task.trial_id] = entry
            progress.update(entry["metrics"])
        cc.run_tasks(client, todo, record)

    def rows(self, tau_values: list[float]) -> list[dict[str, Any]]:
        rows = []
        for tau in tau_values:
            for combo in self.combos:
                metrics = [self.done[t.trial_id]["metrics"] for t in self.trials_at(tau)
                           if t.combination == combo and t.trial_id in self.done]
                key: dict[str, Any] = {"actuator_time_constant_s": tau}
                if combo.values:
                    key["set"] = dict(combo.values)
                rows.append(summarise(key, sorted(metrics, key=lambda m: m["seed"])))
        return rows

    def table_records(self) -> list[dict[str, Any]]:
        records = []
        for trial in self.planned:
            entry = self.done.get(trial.trial_id)
            if entry is not None:
                records.append({"trial_id": entry["trial_id"], **flatten({"set": entry["set"]}),
                                "worker": entry.get("worker"), "worker_host": entry.get("worker_host"),
                                "elapsed_s": entry.get("elapsed_s"),
                                **flatten(entry["metrics"])})
        return records


def _first_unstable(rows: list[dict[str, Any]]) -> float | None:
    return next((r["actuator_time_constant_s"] for r in rows if r["stable"] < r["trials"]), None)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mavts campaign", description=__doc__.splitlines()[0])
    add_common_arguments(parser)
    parser.add_argument("--controller", choices=("tube_mpc", "baseline"), default="tube_mpc")
    parser.add_argument("--trials", type=int, default=50, help="trials per T_a and --set combination (paper: 50)")
    parser.add_argument("--actuator-tau", default=",".join(str(t) for t in PAPER_ACTUATOR_TAUS_S),
                        help="comma-separated T_a values [s] (paper: 0.021,0.041,0.051,0.061,0.07)")
    parser.add_argument("--sweep", default=None, metavar="START:STOP:STEP",
                        help="after the list, increase T_a until stability is first lost")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=v1,v2,...", dest="sets",
                        help="sweep a scenario or airframe value by its YAML path (repeatable), "
                             "e.g. disturbance.load_m_s2=0.5,1,2 or load.mass_kg=4.5,5,5.5")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="local worker processes (default: one per core)")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help="run on this existing Dask scheduler instead of a local cluster")
    parser.add_argument("--connect-timeout", type=float, default=cc.DEFAULT_CONNECT_TIMEOUT_S, metavar="S",
                        help=f"bound on reaching the scheduler, its first worker and every worker's probe "
                             f"(default {cc.DEFAULT_CONNECT_TIMEOUT_S:g} s)")
    parser.add_argument("--seed-base", type=int, default=0, help="trial j uses seed seed_base + j")
    parser.add_argument("--out", required=True, type=Path, metavar="DIR")
    parser.add_argument("--mcap-failures", type=Path, default=None, metavar="DIR",
                        help="keep the 3D replay (Foxglove MCAP) of every trial that fails a constraint in DIR "
                             "(a directory every worker can write: shared storage on a cluster)")
    return parser


def validate(args: argparse.Namespace) -> tuple[list[float], list[float], list[spec.Sweep], list[spec.Combination],
                                                cc.ClusterOptions, dict[str, Any]]:
    """Everything checked before anything runs; ValueError (bad input) or ControllerUnavailable."""
    from mavts_plant.study.controllers import build_controller, check_start_and_goal

    if args.trials < 1:
        raise ValueError(f"--trials = {args.trials} must be >= 1")
    if args.seed_base < 0:
        raise ValueError(f"--seed-base = {args.seed_base} must be >= 0")
    options = cc.ClusterOptions(args.scheduler, args.workers, args.connect_timeout)
    taus = parse_taus(args.actuator_tau)
    sweep = parse_sweep(args.sweep) if args.sweep else []
    airframe_data = spec.load_document("airframe", args.config)
    scenario_data = spec.load_document("scenario", args.scenario)
    sweeps = [spec.parse_set(text, airframe_data, scenario_data) for text in args.sets]
    combos = spec.combinations(airframe_data, scenario_data, sweeps)
    for combo in combos:
        where = ", ".join(f"{n}={v!r}" for n, v in combo.values)
        try:
            airframe, scenario = spec.build_inputs(combo.airframe_data, combo.scenario_data, args.config, args.scenario)
            for j in range(args.trials):  # every start must be admissible before anything runs
                realised = scenario.realise(args.seed_base + j)
            check_start_and_goal(build_controller(args.controller, airframe, realised), realised)
        except ValueError as exc:
            raise ValueError(f"--set {where}: {exc}" if where else str(exc)) from None
    if args.out.exists() and not args.out.is_dir():
        raise ValueError(f"--out {args.out} exists and is not a directory")
    arguments = {"config": args.config, "scenario": args.scenario, "controller": args.controller,
                 "actuator_taus_s": taus, "sweep": args.sweep, "trials": args.trials, "seed_base": args.seed_base,
                 "set": [[s.name, list(s.values)] for s in sweeps], "compile_plant": not args.no_compile,
                 "fc_law": args.fc_law}
    return taus, sweep, sweeps, combos, options, spec.manifest(arguments, airframe_data, scenario_data)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        taus, sweep, sweeps, combos, options, pinned = validate(args)
        resuming = args.out.is_dir() and spec.check_manifest(args.out, pinned)
    except (ValueError, ControllerUnavailable) as exc:
        return input_error("mavts campaign", exc)

    campaign = Campaign(args, combos, sweeps)
    campaign.trials_dir.mkdir(parents=True, exist_ok=True)
    (args.out / SUMMARY_FILE).unlink(missing_ok=True)
    if not resuming:
        write_json_atomic(args.out / spec.MANIFEST_FILE, pinned)
    campaign.load_done()
    wall0 = time.perf_counter()
    run_taus, state, error = list(taus), "complete", None
    progress = Progress(quiet=args.quiet)
    try:
        if not args.no_compile:
            _warm_plant_cache(combos, args, taus)
        with cc.open_client(options) as client:
            cc.check_workers(client, options.connect_timeout_s)
            progress.attach(client, cc.Throttle(lambda: cc.busy_workers(client), 1.0))
            campaign.run(client, taus, progress)
            if sweep and _first_unstable(campaign.rows(taus)) is None:
                for tau in (t for t in sweep if t > max(taus)):
                    run_taus.append(tau)
                    campaign.run(client, [tau], progress)
                    if _first_unstable(campaign.rows([tau])) is not None:
                        break
    except KeyboardInterrupt:
        state = "interrupted"
    except cc.ClusterError as exc:
        state, error = "cluster_error", str(exc)
    finally:
        progress.close()
    summary = _write_results(args, campaign, taus, run_taus, sweeps, state, error, time.perf_counter() - wall0)
    if error is not None:
        print(f"mavts campaign: error: {error}", file=sys.stderr)
        return EXIT_CLUSTER
    print(format_table(summary["rows"] + summary["sweep_rows"], tuple(s.name for s in sweeps)))
    if state == "interrupted":
        print(f"campaign interrupted: {summary['trials_missing']} of {summary['trials_planned']} trials missing; "
              f"the same command finishes it", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(f"stability first lost at T_a = {summary['first_unstable_actuator_time_constant_s']} s "
          f"(paper: above 0.07 s); wall time {summary['wall_time_s']:.0f} s")
    return 0


def _write_results(args: argparse.Namespace, campaign: Campaign, taus: list[float], run_taus: list[float],
                   sweeps: list[spec.Sweep], state: str, error: str | None, wall_s: float) -> dict[str, Any]:
    """``trials.parquet`` and, last, ``summary.json`` from every trial written so far."""
    if not campaign.planned:  # stopped before the first submission: the main phase is the plan
        campaign.planned = [t for tau in taus for t in campaign.trials_at(tau)]
    write_trials_table(args.out / TRIALS_TABLE, campaign.table_records())
    rows, sweep_rows = campaign.rows(taus), campaign.rows(run_taus[len(taus):])
    missing = sum(t.trial_id not in campaign.done for t in campaign.planned)
    summary = {"config": args.config, "scenario": args.scenario, "controller": args.controller,
               "trials_per_tau": args.trials, "seeds": [args.seed_base, args.seed_base + args.trials - 1],
               "set": {s.name: list(s.values) for s in sweeps},
               "cluster": args.scheduler or f"LocalCluster({args.workers} workers)",
               "complete": state == "complete" and missing == 0, "state": state, "error": error,
               "trials_planned": len(campaign.planned), "trials_done": len(campaign.planned) - missing,
               "trials_missing": missing,
               "trials_failed": sum("error" in campaign.done[t.trial_id]["metrics"] for t in campaign.planned
                                    if t.trial_id in campaign.done),
               "rows": rows, "sweep_rows": sweep_rows,
               "first_unstable_actuator_time_constant_s": _first_unstable(rows + sweep_rows),
               "paper_first_unstable_actuator_time_constant_s": "> 0.07",
               "wall_time_s": wall_s}
    write_json_atomic(args.out / SUMMARY_FILE, summary)
    return summary


def _warm_plant_cache(combos: list[spec.Combination], args: argparse.Namespace, taus: list[float]) -> None:
    """Compile the plant library once here, so local workers (and remote ones sharing
    ``MAVTS_CACHE_DIR``) only load the cached .so instead of all compiling it at once.

    T_a is an input of the compiled Function, so one build per document combination serves every T_a.
    """
    from mavts_plant.study.simulator import SimulationSettings, build_plant

    for combo in combos:
        airframe, scenario = spec.build_inputs(combo.airframe_data, combo.scenario_data, args.config, args.scenario)
        build_plant(airframe, scenario, SimulationSettings(actuator_time_constant_s=taus[0], compile_plant=True))


if __name__ == "__main__":
    raise SystemExit(main())

"""``scripts/mavts bench campaign``: throughput and overhead of the campaign's scheduling on Dask.

The same trials (``campaign_worker.run_trial``, ``--scenario`` seeds 0..N-1) run through:

* the campaign's path: a Dask ``LocalCluster`` (``campaign_cluster.open_client`` and
  ``run_tasks``) with 2 workers and with 1 worker;
* a reference: a ``multiprocessing`` pool of 2 spawned processes (``imap_unordered``), the way
  campaigns were scheduled on one machine before Dask; it exists here only as the yardstick.

Pool (2), Dask (2) and Dask (1) take turns ``--repeats`` times, so load drifting on the machine
touches all three alike.
Throughput counts from the first submission to the last result, once the pool's or the
cluster's processes are up (their start-up, paid once per campaign, is reported on its own).

Figures (``--json FILE`` writes ``{"figures": {name: {"value", "unit", "target"}}, "details": {...}}``):

* ``campaign_trials_per_s``: Dask, 2 local workers.
* ``pool_trials_per_s``: the reference pool, 2 processes.
* ``campaign_vs_pool_ratio``: the two above (target >= 0.95).
* ``campaign_scheduler_overhead_ms``: per trial, 1 worker: (first submission to last result
  minus the trials' own time on the worker) / trials: what scheduling, transfer and the
  client's bookkeeping add to a trial.
* ``campaign_scaling_1_to_2_workers``: trials/s with 2 workers / trials/s with 1.
* ``campaign_10000_trials_64_cores_projection_s``: ceil(10000 / 64) x (paper-length trial +
  overhead), the trial scaled from this scenario's duration to the paper's 20 s.
"""
from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

from mavts_plant.study import campaign_cluster as cc
from mavts_plant.study import campaign_spec as spec
from mavts_plant.study.campaign_worker import TrialTask, run_trial

PAPER_TRIAL_DURATION_S = 20.0
PROJECTED_TRIALS = 10_000
PROJECTED_CORES = 64
TARGET_RATIO = 0.95


def make_tasks(config: str, scenario: str, trials: int, tau: float) -> tuple[list[TrialTask], float]:
    """The bench's trials and the scenario's duration [s]."""
    airframe_data = spec.load_document("airframe", config)
    scenario_data = spec.load_document("scenario", scenario)
    digests = (spec.document_digest(airframe_data), spec.document_digest(scenario_data))
    tasks = [TrialTask(f"bench_seed_{j:05d}", config, scenario, airframe_data, scenario_data, digests, "tube_mpc",
                       tau, j, True, "compiled") for j in range(trials)]
    return tasks, float(scenario_data["duration_s"])


def run_pool(tasks: list[TrialTask], workers: int) -> dict[str, float]:
    """Wall time of the reference pool from the first submission to the last result [s], and its start [s]."""
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(processes=workers) as pool:
        pool.map(time.sleep, [0.2] * workers, chunksize=1)  # every process booted, as a cluster's are
        t1 = time.perf_counter()
        results = list(pool.imap_unordered(run_trial, tasks))
        t2 = time.perf_counter()
    errors = [r["metrics"]["error"] for r in results if "error" in r["metrics"]]
    if errors:
        raise RuntimeError(f"bench trials failed: {errors}")
    return {"submit_to_last_s": t2 - t1, "start_s": t1 - t0}


def run_dask(tasks: list[TrialTask], workers: int) -> dict[str, float]:
    """Wall time from the first submission to the last result [s], the cluster's start [s], the trials' own times [s]."""
    results: list[dict] = []
    t0 = time.perf_counter()
    with cc.open_client(cc.ClusterOptions(workers=workers)) as client:
        cc.check_workers(client, cc.DEFAULT_CONNECT_TIMEOUT_S)
        t1 = time.perf_counter()
        cc.run_tasks(client, tasks, lambda task, result: results.append(result))
        t2 = time.perf_counter()
    errors = [r["metrics"]["error"] for r in results if "error" in r["metrics"]]
    if errors:
        raise RuntimeError(f"bench trials failed: {errors}")
    return {"submit_to_last_s": t2 - t1, "start_s": t1 - t0,
            "trial_sum_s": sum(r["elapsed_s"] for r in results)}


def measure(config: str, scenario: str, trials: int, tau: float, repeats: int) -> dict:
    from mavts_plant.study.simulator import SimulationSettings, build_plant

    tasks, duration_s = make_tasks(config, scenario, trials, tau)
    airframe, sc = spec.build_inputs(tasks[0].airframe_data, tasks[0].scenario_data, config, scenario)
    build_plant(airframe, sc, SimulationSettings(actuator_time_constant_s=tau))  # compiled once, not in the timing
    pools, twos, ones = [], [], []
    for _ in range(repeats):  # interleaved, so load drifting on the machine touches all three alike
        pools.append(run_pool(tasks, 2))
        twos.append(run_dask(tasks, 2))
        ones.append(run_dask(tasks, 1))
    pool_tps = trials * repeats / sum(p["submit_to_last_s"] for p in pools)
    dask_tps = trials * repeats / sum(d["submit_to_last_s"] for d in twos)
    one_tps = trials * repeats / sum(o["submit_to_last_s"] for o in ones)
    overhead_s = sum(o["submit_to_last_s"] - o["trial_sum_s"] for o in ones) / (trials * repeats)
    trial_s = sum(o["trial_sum_s"] for o in ones) / (trials * repeats)
    paper_trial_s = trial_s * PAPER_TRIAL_DURATION_S / duration_s
    projection_s = math.ceil(PROJECTED_TRIALS / PROJECTED_CORES) * (paper_trial_s + max(overhead_s, 0.0))
    figures = {
        "campaign_trials_per_s": {"value": dask_tps, "unit": "1/s", "target": "(2 local workers)"},
        "pool_trials_per_s": {"value": pool_tps, "unit": "1/s", "target": "(reference: pool of 2)"},
        "campaign_vs_pool_ratio": {"value": dask_tps / pool_tps, "unit": "-", "target": f">= {TARGET_RATIO}"},
        "campaign_scheduler_overhead_ms": {"value": overhead_s * 1e3, "unit": "ms", "target": "report"},
        "campaign_scaling_1_to_2_workers": {"value": dask_tps / one_tps, "unit": "-", "target": "<= 2 (2 cores)"},
        "campaign_10000_trials_64_cores_projection_s": {"value": projection_s, "unit": "s", "target": "report"},
    }
    details = {"scenario": scenario, "trials_per_run": trials, "repeats": repeats, "actuator_tau_s": tau,
               "trial_wall_s": trial_s, "paper_trial_wall_s": paper_trial_s,
               "cluster_start_s": sum(d["start_s"] for d in twos) / repeats,
               "pool_start_s": sum(p["start_s"] for p in pools) / repeats, "one_worker_trials_per_s": one_tps,
               "client_limit_trials_per_s": 1.0 / overhead_s if overhead_s > 0 else None,
               "load_average_1min_before": os.getloadavg()[0]}
    return {"figures": figures, "details": details}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mavts bench campaign", description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="paper_6quad")
    parser.add_argument("--scenario", default="short", help="scenario of the trials (default short, 8 s)")
    parser.add_argument("--trials", type=int, default=6, help="trials per run (default 6)")
    parser.add_argument("--repeats", type=int, default=2, help="rounds of pool, Dask 2, Dask 1 (default 2)")
    parser.add_argument("--actuator-tau", type=float, default=0.041, metavar="T")
    parser.add_argument("--json", type=Path, default=None, metavar="FILE")
    args = parser.parse_args(argv)
    try:
        if args.trials < 2 or args.repeats < 1:
            raise ValueError(f"--trials = {args.trials} must be >= 2 and --repeats = {args.repeats} >= 1")
        spec.load_document("airframe", args.config)
        spec.load_document("scenario", args.scenario)
    except ValueError as exc:
        print(f"mavts bench campaign: error: {exc}", file=sys.stderr)
        return 2
    load = os.getloadavg()[0]
    result = measure(args.config, args.scenario, args.trials, args.actuator_tau, args.repeats)
    result["details"]["load_average_1min_before"] = load
    for name, f in result["figures"].items():
        print(f"{name:44} {f['value']:12.3f} {f['unit']:>4}   target {f['target']}")
    print("details: " + ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}"
                                  for k, v in result["details"].items()))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""What a Dask worker runs for a campaign: one trial, and the probe of its environment.

A worker process keeps, across the trials it is given, the built plant (its compiled
CasADi step Function) and the built controller (its NMPC with the compiled QP-data
library loaded) in module-level caches keyed by the content of the trial's airframe and
scenario documents; a controller is ``reset()`` before each trial, which gives the same
run as a fresh one (``test/test_campaign_dask.py`` checks trials against ``mavts sim``).
The functions here are importable by name, so any worker started with the project's
environment (``scripts/activate``) can deserialise them.
"""
from __future__ import annotations

import hashlib
import platform
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

# Per worker process: plant caches and controllers, keyed by the documents' digests.
_PLANT_CACHES: dict[tuple[str, str], dict] = {}
_CONTROLLERS: dict[tuple[str, str, str], Any] = {}
_INPUTS: dict[tuple[str, str], tuple[Any, Any]] = {}
_SOURCE_PACKAGES = ("mavts_controller", "mavts_plant")


@dataclass(frozen=True)
class TrialTask:
    """Everything a worker needs for one trial (no file of the client's machine is read)."""

    trial_id: str
    config: str
    scenario: str
    airframe_data: dict
    scenario_data: dict
    digests: tuple[str, str]  # (airframe, scenario) document digests: the caches' key
    controller: str
    actuator_time_constant_s: float
    seed: int
    compile_plant: bool
    fc_law: str
    mcap_failures_dir: str = ""  # campaign --mcap-failures: where a trial that fails a constraint keeps its MCAP


def _inputs(task: TrialTask) -> tuple[Any, Any]:
    if task.digests not in _INPUTS:
        from mavts_plant.study.campaign_spec import build_inputs
        _INPUTS[task.digests] = build_inputs(task.airframe_data, task.scenario_data, task.config, task.scenario)
    return _INPUTS[task.digests]


def _controller(task: TrialTask, airframe: Any, realised: Any) -> Any:
    """The worker's controller for these documents, reset; built on first use.

    The obstacles are part of the key: they come from the scenario, not from the seed,
    but a scenario that randomised them would need its own controller.
    """
    from mavts_plant.study.controllers import build_controller

    key = (*task.digests, f"{task.controller}:{realised.obstacle_centres_m.tobytes().hex()}:"
                          f"{realised.obstacle_radii_m.tobytes().hex()}")
    controller = _CONTROLLERS.get(key)
    if controller is None:
        controller = _CONTROLLERS[key] = build_controller(task.controller, airframe, realised)
    elif hasattr(controller, "reset"):
        controller.reset()
    return controller


def run_trial(task: TrialTask) -> dict[str, Any]:
    """One trial on this worker: ``{"trial_id", "metrics", "worker", "worker_host", "elapsed_s"}``.

    A trial that raises is a result (unstable, with its ``error``), not the end of the campaign.
    """
    start = time.perf_counter()  # a first trial's imports count as the trial's time, not the scheduler's
    from mavts_plant.study.metrics import compute_metrics
    from mavts_plant.study.simulator import SimulationSettings, simulate

    try:
        airframe, scenario = _inputs(task)
        settings = SimulationSettings(controller=task.controller, seed=task.seed,
                                      actuator_time_constant_s=task.actuator_time_constant_s,
                                      compile_plant=task.compile_plant, fc_law=task.fc_law)
        realised = scenario.realise(task.seed)
        controller = _controller(task, airframe, realised)
        result = simulate(airframe, scenario, settings, controller=controller,
                          plant_cache=_PLANT_CACHES.setdefault(task.digests, {}))
        metrics = compute_metrics(result)
        if task.mcap_failures_dir:
            from mavts_plant.study.viz_sim import keep_failed_trial
            kept = keep_failed_trial(result, metrics, task.mcap_failures_dir, airframe)
            if kept is not None:
                metrics["mcap"] = kept
    except Exception as exc:  # noqa: BLE001 - a crashing trial is a failed trial, recorded as such
        metrics = {"seed": task.seed, "actuator_time_constant_s": task.actuator_time_constant_s,
                   "controller": task.controller, "stable": False, "constraints_fulfilled": False,
                   "error": f"{type(exc).__name__}: {exc}"}
    return {"trial_id": task.trial_id, "metrics": metrics, "worker": _worker_address(),
            "worker_host": platform.node(), "elapsed_s": time.perf_counter() - start}


def _worker_address() -> str | None:
    """The Dask worker running this call (None outside a Dask worker)."""
    try:
        from distributed import get_worker
        return get_worker().address
    except (ImportError, ValueError):
        return None


def source_digest() -> str:
    """SHA-256 (16 hex digits) over the Python sources and YAML files of the packages a trial runs."""
    import importlib

    digest = hashlib.sha256()
    for package in _SOURCE_PACKAGES:
        root = Path(importlib.import_module(package).__file__).parent
        for path in sorted(p for p in root.rglob("*") if p.suffix in (".py", ".yaml") and "__pycache__" not in p.parts):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def probe() -> dict[str, str]:
    """What decides a trial's result on this process: Python, numpy and CasADi versions, the project sources."""
    import casadi
    import numpy

    return {"python": platform.python_version(), "numpy": numpy.__version__, "casadi": casadi.__version__,
            "mavts_sources": source_digest(), "host": platform.node()}
